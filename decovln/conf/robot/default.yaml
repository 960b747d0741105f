# The streaming robot (task=robot): houses simulator in continuous time, camera streamed to the server.
server: inprocess            # ws://HOST:PORT of a running task=serve, or inprocess (start one here)
token: ${serve.token}
split: val_unseen
episode_index: 0
num_episodes: 1
instruction_wav: null        # a WAV file whose words replace the instruction (needs the `robot` extra)
camera_hz: 10.0              # frames per simulated second (rounded to whole control ticks)
control_hz: 20.0             # controller ticks per simulated second
time_scale: 1.0              # simulated seconds per wall second (1: real time)
request_at: 0.5              # ask for the next chunk when this share of the current one is left (0: stop-and-go)
request_lead: 1.5            # ... or sooner, when less is left than this many round trips take (0: off)
execution: pose              # pose: the chunk's relative pose as one smooth motion; actions: one action at a time
watchdog_s: 1.0              # brake to rest when no chunk came this long after asking
max_time_s: 120.0            # simulated seconds before the episode ends without STOP
image_format: jpeg           # jpeg | raw
jpeg_quality: 90
max_outbox_frames: 8         # frames queued for sending; the oldest is dropped (counted) beyond this
backoff_initial_s: 0.2       # reconnect delays double from this ...
backoff_max_s: 3.0           # ... up to this
reconnect_timeout_s: 30.0    # wall seconds without a server (never reached, or lost and not back) before the robot
                             #   stops the base, records the episode as server_lost and exits with status 3
delay_ms: 0.0                # injected one-way network delay (a loopback proxy), for measurements
jitter_ms: 0.0               # uniform jitter on that delay
controller:                  # unicycle limits and the pose law's gains
  max_linear: 0.5            # m/s
  max_angular: 1.2           # rad/s
  max_linear_accel: 1.0      # m/s^2
  max_angular_accel: 4.0     # rad/s^2
  position_tolerance: 0.03   # m
  heading_tolerance: 0.03    # rad
  k_rho: 4.0
  k_alpha: 8.0
  k_beta: -2.0
  stall_s: 1.0               # no progress this long (blocked): the target counts as reached
