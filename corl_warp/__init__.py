"""corl_warp: underwater vehicles on Warp and Newton."""
