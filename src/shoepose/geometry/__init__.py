"""Cameras, rigid transforms and point clouds (metres, OpenCV camera frame)."""
