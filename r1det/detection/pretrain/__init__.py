"""``r1det pretrain``: trains the off-line stage on simulated pre-training objects (never the test
objects) and writes the shipped weights and model card."""
