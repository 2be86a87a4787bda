"""The refinement phase (the paper's weak-supervision system), as library objects without the bus.

One file per part, each wrapped by a thin module in :mod:`r1det.modules`:

* :mod:`r1det.refinement.exploration`: the explorer's table-view trajectory (``sim/exploration.toml``);
* :mod:`r1det.refinement.selection`: the weakly-supervised selector (score, self-label, ask);
* :mod:`r1det.refinement.tracking`: the annotation tracker (propagates a human's boxes, decides when to re-ask);
* :mod:`r1det.refinement.teacher`: the simulated human, answering from the simulator's ground truth.

The messages between them and the ports that carry them: ``docs/refinement.md``.
"""
