"""Depth input: frames and cameras, segmentation, recordings, sources, a synthetic Kinect.

Uses the model (``handviz.model``) and nothing else of ours.
"""
