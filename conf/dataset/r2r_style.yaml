# Short R2R-style episodes generated on the simulator's scenes.
name: r2r_style
seed: ${seed}
