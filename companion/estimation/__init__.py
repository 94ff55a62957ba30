"""State estimation on the companion: the pose fuser (:mod:`.pose_filter`)."""

from companion.estimation.pose_filter import PoseFilter, PoseFilterParams, cv_model, gated_update

__all__ = ["PoseFilter", "PoseFilterParams", "cv_model", "gated_update"]
