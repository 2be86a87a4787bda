"""Perception: depth-blob ground truth for hand-held objects, gaze geometry."""
