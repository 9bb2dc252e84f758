"""The bundled ``brass/pointcloud_filter`` service: crop, self-occlusion (robot link boxes),
voxel downsampling and outlier removal of point clouds."""

from .service import PointCloudFilter

__all__ = ["PointCloudFilter"]
