"""Vision: camera sources, synthetic camera, tag detection, floor calibration, foot tracking.

The paper's set-up (Fig. 3): a webcam over the walking area, tag36h11 reference markers on the
floor for the image-to-floor mapping, and a tag on each foot for the sole poses.

Modules, one concept each:

* :mod:`~nao_lab.vision.camera`: the :class:`Camera` interface and :class:`Frame`.
* :mod:`~nao_lab.vision.device_camera`, :mod:`~nao_lab.vision.file_camera`,
  :mod:`~nao_lab.vision.synthetic_camera`: the sources; :mod:`~nao_lab.vision.sources`
  maps a source description to one.
* :mod:`~nao_lab.vision.tag36h11`, :mod:`~nao_lab.vision.render`: tag patterns and rendering.
* :mod:`~nao_lab.vision.intrinsics`, :mod:`~nao_lab.vision.camera_model`: the camera model.
* :mod:`~nao_lab.vision.layout`, :mod:`~nao_lab.vision.feet`: marker layout and foot tags.
* :mod:`~nao_lab.vision.detector`: pupil-apriltags behind a validated interface.
* :mod:`~nao_lab.vision.calibration`, :mod:`~nao_lab.vision.annotate`: floor calibration.
* :mod:`~nao_lab.vision.foot_pose`, :mod:`~nao_lab.vision.foot_tracker`: sole poses.
* :mod:`~nao_lab.vision.scenes`: still and scripted scenes, random set-ups.

Accuracy (synthetic frames of the default camera, measured by ``tools/bench_vision.py``):
calibration ~0.15-0.2 mm RMS at the markers; sole position ~0.1 mm RMS and yaw ~0.06 deg RMS
with the tag-height correction, against ~22 mm RMS (29 mm max) with a floor-only homography
(the parallax of a tag 45 mm above the floor seen from 1.5 m). The same targets (calibration
<= 1 mm, position <= 2 mm, yaw <= 0.5 deg RMS) hold over the set-ups of
:data:`nao_lab.vision.scenes.SETUP_RANGES` (``tools/sweep_vision_scenes.py``): camera 1.2-1.8 m
high and 0.4-0.9 m beside the path, 65-90 deg horizontal field of view, |k1| <= 0.15,
|k2| <= 0.2, floor markers of 0.08-0.15 m (at least 4 in view, not on one line), foot tags of
0.05-0.08 m at 0.02-0.06 m above the sole. A foot tag should span at least ~30 px in the image
(the full-frame search runs at quad_decimate 2).

Without intrinsics, ``nao-lab calibrate`` estimates a distortion-free camera matrix from the
markers (square pixels, centred principal point) and solves the pose with it (``--homography-only``
keeps the floor homography alone):
on the default camera the sole error drops from ~21 mm (floor homography) to ~1.7 mm RMS, but
only lenses with little distortion get there; the calibration residual shows whether yours does.
"""
