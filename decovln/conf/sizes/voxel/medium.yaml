# The same sizes as scale=small (medium adds data and passes, not parameters).
defaults:
  - small
  - _self_
