"""Default settings of the diagnosis, in one module that imports nothing heavy, so that the
command line reads them without loading the library."""

from ..sysid.defaults import HORIZON, WINDOW

__all__ = ["WINDOW", "HORIZON", "FOLDS", "NULL_REPLICATES", "PERMUTATIONS", "ADD_BLOCKS"]

# WINDOW [s]: the weak-form window (hop WINDOW / 2), as the fit's
# HORIZON [s]: multiple-shooting horizon of the velocity errors and of the nonlinear fits, as the fit's
FOLDS = 5  # contiguous cross-validation blocks per trial (logs), random folds (tables)
NULL_REPLICATES = 4  # parametric-bootstrap replicates of the null (logs)
PERMUTATIONS = 20  # permutations of the null (tables)
ADD_BLOCKS = 6  # --add: contiguous blocks per trial, even ones train, odd ones test
