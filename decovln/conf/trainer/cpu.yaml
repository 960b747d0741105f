# Force CPU training (the embedded default machine).
defaults:
  - default
  - _self_
accelerator: cpu
devices: 1
