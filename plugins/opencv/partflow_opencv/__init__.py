"""OpenCV-based trackers for partflow."""
