"""Drake LeafSystems: thin wrappers that declare ports and state and call the math in eyehand.vision."""
