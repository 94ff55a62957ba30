"""State estimation on the companion: the pose fuser (:mod:`.pose_filter`)."""

from companion.estimation.pose_filter import PoseFilter, cv_model, gated_update

__all__ = ["PoseFilter", "cv_model", "gated_update"]
