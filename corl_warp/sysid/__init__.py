"""System identification: fit effect coefficients of a hydrodynamic model to vehicle logs.

- :mod:`corl_warp.sysid.coastdown`: the paper's linear diagonal drag from coast-down trials.
"""
