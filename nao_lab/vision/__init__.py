"""Vision: camera sources, synthetic camera, tag detection, floor calibration, foot tracking."""
