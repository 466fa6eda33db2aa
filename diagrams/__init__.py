"""Builders that wire systems into Diagrams from a typed scenario, and the eyehand command line."""
