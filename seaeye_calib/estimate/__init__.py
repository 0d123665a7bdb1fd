"""The detector runner (``seaeye estimate``): frames → horizon → attitude → detector → waterline →
range and bearing, per frame.

``attitude``: this frame's pitch and roll from its horizon (pure JAX). ``scene``: what a detector may
know about a frame (vision/detection.py's FrameScene). ``ranging``: detections → range, footprint
interval, σ and bearing. ``runner``: the per-frame loop and its outputs (JSON lines, annotated
frames, NMEA TTM).
"""
