"""Evaluation: Pascal VOC 2007 mAP and report figures."""
