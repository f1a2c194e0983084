"""The training stage: shards -> trained runs -> an evaluation report (docs/training.md)."""

from straw3d import public_api

__all__ = public_api(globals(), {
    "train": "straw3d.train.trainer",  # one model on one fold -> a run folder
    "load_run": "straw3d.train.predict",
    "predict_keypoints": "straw3d.train.predict",
    "predict_theta_deg": "straw3d.train.predict",
    "predict_direction": "straw3d.train.predict",
})
