"""The one rasteriser and drawing module: scene arrays in, a BEV raster ``[C, H, W]`` or a matplotlib figure out.

``rasterize_bev`` (numpy only) serves models; ``render_figure`` / ``save_gif`` (matplotlib, extra ``viz``) serve
people. Both consume ``geometry.ego_frame_scene``, the scene in one ego frame.
"""

from dreamerad_data.render.geometry import EgoFrameScene, ego_frame_scene, ego_poses_over_horizon
from dreamerad_data.render.raster import BEV_CHANNELS, RasterConfig, rasterize_bev, rasterize_frame

__all__ = [
    "BEV_CHANNELS", "EgoFrameScene", "RasterConfig", "ego_frame_scene", "ego_poses_over_horizon", "rasterize_bev",
    "rasterize_frame",
]
