"""Core maths shared by every layer: rotations, seeded random streams, the jit decorator."""
