"""The on-line stage, trained on the robot in seconds: FALKON classifiers with Minibootstrap, the RLS box
refiner, the stacked scorer, the per-class feature dataset and :class:`~r1det.detection.online.detector.OnlineDetector`.
The configs in :mod:`~r1det.detection.online.config` import without torch."""
