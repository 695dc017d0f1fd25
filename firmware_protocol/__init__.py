"""Wire protocol between host and amplifier. Knows nothing of control."""
