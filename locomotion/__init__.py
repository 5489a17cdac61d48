"""Temporal transfer of locomotion style for BVH motion capture."""
from .bvh import BvhError, BvhLimits, read_bvh, write_bvh
from .skeleton import Motion, Skeleton

__all__ = ["BvhError", "BvhLimits", "Motion", "Skeleton", "read_bvh", "write_bvh"]
