"""Shoe instance segmentation: Algorithm 2 composites in COCO format, Mask R-CNN training and evaluation."""
