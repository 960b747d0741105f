# Twice small's correction budget, gathered in rounds of twice as many episodes.
defaults:
  - small
  - _self_
budget: 2000
round_episodes: 64
