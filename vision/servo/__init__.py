"""Visual servo math: the control laws, resolved rates, stability models, the free camera, target motion."""
