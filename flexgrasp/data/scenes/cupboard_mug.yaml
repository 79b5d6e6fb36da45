# The demo scene of flexgrasp: a mug on the middle shelf of an open cupboard.
# World frame: z up, floor at z = 0, metres. The cupboard (0.8 m wide, 0.4 m deep, 1.8 m
# high, 2 cm panels) stands with its open front on the plane y = 0, so a person reaches in
# from y < 0. Copy this file to describe your own scene: every mesh entry takes `mesh:`
# (a file, relative to this YAML), `grab:` (a GRAB object from myosuite 2.12.2) or `box:`
# (sides), with a `position` and an optional `rotation_deg` (extrinsic x, y, z, degrees).
name: cupboard_mug
units: m
object:
  grab: mug
  position: [0.05, 0.14, 0.9625]   # on the shelf top (z = 0.91), 14 cm deep
  rotation_deg: [0, 0, 60]
obstacles:
  - box: [0.02, 0.40, 1.80]        # left side panel
    position: [-0.39, 0.20, 0.90]
  - box: [0.02, 0.40, 1.80]        # right side panel
    position: [0.39, 0.20, 0.90]
  - box: [0.80, 0.02, 1.80]        # back panel
    position: [0.0, 0.39, 0.90]
  - box: [0.76, 0.38, 0.02]        # bottom
    position: [0.0, 0.19, 0.01]
  - box: [0.76, 0.38, 0.02]        # lower shelf
    position: [0.0, 0.19, 0.45]
  - box: [0.76, 0.38, 0.02]        # middle shelf: the mug stands on it
    position: [0.0, 0.19, 0.90]
  - box: [0.76, 0.38, 0.02]        # upper shelf
    position: [0.0, 0.19, 1.35]
  - box: [0.80, 0.40, 0.02]        # top
    position: [0.0, 0.20, 1.79]
