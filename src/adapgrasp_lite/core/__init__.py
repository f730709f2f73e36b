"""The grasp and what judges it: representation, rotated IoU, camera, metrics, object catalogue, run profiles."""
