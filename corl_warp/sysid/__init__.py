"""System identification: fit effect coefficients of a hydrodynamic model to vehicle logs.

- :mod:`corl_warp.sysid.replay`: logs as trials, multiple-shooting predictions, the residual wrench;
- :mod:`corl_warp.sysid.weakform`: the weak (integral) form of the equations of motion on the logs;
- :mod:`corl_warp.sysid.regressors`: the fittable effects and their regressors, collected from the effect
  classes (each declares its :class:`~corl_warp.effects.fitting.FitSpec`);
- :mod:`corl_warp.sysid.lag`, :mod:`corl_warp.sysid.stats`: the thrust lag, noise levels, robust covariance;
- :mod:`corl_warp.sysid.fit`: weak-form and multiple-shooting fits of chosen parameters;
- :mod:`corl_warp.sysid.compare`: several models on the same logs;
- :mod:`corl_warp.sysid.coastdown`: the paper's linear diagonal drag from coast-down trials;
- :mod:`corl_warp.sysid.trials`: synthetic identification trials made by the Simulator.

:mod:`corl_warp.diagnose` builds on the public names of these modules.
"""
