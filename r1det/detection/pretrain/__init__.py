"""``r1det pretrain``: trains the off-line stage on simulated pre-training objects (never the test
objects) and writes the shipped weights and model card.

By job: ``config`` (settings), ``frames`` (which frames), ``data`` (frames and the trunk cache),
``schedule`` (batches and learning rate), ``loop`` (training, feature statistics), ``recall``,
``model_card``, ``run`` (one run: caches, train and ship, evaluate) and ``train`` (the command line)."""
