"""The detector's behaviour behind ``r1det module detector``, without Zenoh: states and commands,
teaching from blob boxes, refinement, and the model store."""
