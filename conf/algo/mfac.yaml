# MFAC: mean-field actor-critic, mean action of all neighbours within R, trained on-policy.
# Options: MFACConfig in gamfq_trl/algorithms/mfac.py.
defaults:
  - base_mfac
  - _self_
