"""The files shipped inside the package: the embedded anny priors, the pose corpus they were
trained on, and the demo scene; :mod:`flexgrasp.data.objects` reads the GRAB object set.

The ``flexgrasp train`` commands write files of these names into a folder the user chooses;
the package's own copies are replaced only by hand (README, "The priors").
"""

from __future__ import annotations

from pathlib import Path

#: the folder of the shipped files
DATA_DIR = Path(__file__).resolve().parent
#: pose VAE over anny's body joints (``flexgrasp train pose-prior``)
POSE_PRIOR_FILE = DATA_DIR / "anny_pose_prior.pt"
#: pose-ground MLP: body pose -> pelvis pitch and roll over the floor (same command)
POSE_GROUND_FILE = DATA_DIR / "anny_pose_ground.pt"
#: its correction for other anny body shapes (``flexgrasp train pose-ground-shape``)
POSE_GROUND_SHAPE_FILE = DATA_DIR / "anny_pose_ground_shape.pt"
#: the pose corpus both were trained on (same command)
POSE_CORPUS_FILE = DATA_DIR / "anny_pose_corpus.pt"
#: GrabNet-style grasp prior for the anny right hand (``flexgrasp train grasp-prior``)
GRASP_PRIOR_FILE = DATA_DIR / "anny_grasp_prior.pt"
#: the example scene: a mug on a shelf of an open cupboard
DEMO_SCENE = DATA_DIR / "scenes" / "cupboard_mug.yaml"

__all__ = [
    "DATA_DIR",
    "DEMO_SCENE",
    "GRASP_PRIOR_FILE",
    "POSE_CORPUS_FILE",
    "POSE_GROUND_FILE",
    "POSE_GROUND_SHAPE_FILE",
    "POSE_PRIOR_FILE",
]
