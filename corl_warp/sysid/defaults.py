"""Default settings of system identification (the fit and the weak form), in one module that
imports nothing, so that the command line reads them without loading the library."""

__all__ = ["WINDOW", "HORIZON", "ESTIMATE_COND_LIMIT", "MAX_NFEV"]

WINDOW = 1.0  # [s] weak-form window (hop WINDOW / 2)
HORIZON = 2.0  # [s] multiple-shooting window of the nonlinear fit
#: condition number of the column-scaled design (Jacobian) above which the parameters loading on its
#: near-null directions are flagged collinear: not identifiable, kept at their input values, not reported
ESTIMATE_COND_LIMIT = 1.0e3
MAX_NFEV = 60  # nonlinear fit: most function evaluations
