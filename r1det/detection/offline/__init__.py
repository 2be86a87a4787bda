"""The off-line stage, trained once (``r1det pretrain``) and frozen on the robot: EfficientNet-Lite0
backbone, FPN neck, RPN, RoI feature head, their weights file, feature normalisation, and the
:class:`~r1det.detection.offline.extractor.FeatureExtractor` that turns an image into proposals and
their features."""
