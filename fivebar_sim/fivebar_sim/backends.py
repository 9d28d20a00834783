"""Names of the plant's closed-chain dynamics formulations (:mod:`fivebar_sim.dynamics`), without
importing them (Pinocchio and the compiled kernels take ~0.5 s to import): what a scenario or a
parameter may name. ``dynamics.BACKENDS`` maps each name to its class."""

BACKEND_NAMES = ("pinocchio", "kkt")
#: The plant's formulation when none is named: the closed-form KKT (same physics as Pinocchio, see
#: fivebar_sim.dynamics; about twice the headless speed).
DEFAULT_BACKEND = "kkt"
