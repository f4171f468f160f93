"""Baseline follower controllers, each in its own module, all implementing
`control.base.FollowerController`; the secure controller of the paper is `control/secure.py`
(and its no-compensation variant `dsc-rbfn` is the same class with a_hat fixed at 0).

- kinematic.py     Desai, Ostrowski & Kumar (IEEE T-RA 2001) l-psi feedback linearisation at
                   the kinematic level + computed torque on the nominal model
- exact_model.py   the ideal reference: the same outer law on clean leader data, computed torque
                   with the true M, C, D and tau_d (reads `Measurement.oracle`)
- sliding_mode.py  robust two-level sliding-mode formation control with boundary layers, in the
                   spirit of Defoort et al. (the paper's reference [24])

Internal: the public API is `phalanx` itself (phalanx/__init__.py)."""
