"""r1det."""
