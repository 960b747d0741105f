# The policy server (task=serve, and task=robot robot.server=inprocess). A host other than loopback
# needs a token, shared with the robots (robot.token); set it via DECOVLN_SERVE_TOKEN to keep it off
# the command line.
host: 127.0.0.1
port: 8765
token: ${oc.env:DECOVLN_SERVE_TOKEN,null}
max_sessions: 4              # robots served at once; a new robot takes the slot of the longest-detached session
                             #   (dropped without bye, kept for resume; its robot gets session_expired), else
                             #   gets too_many_sessions
max_pending: 32              # connections that have not opened a session yet (a pool apart from the sessions'); a
                             #   newcomer over it closes the longest-waiting one of the address holding most of
                             #   the pool (too_many_connections, retry_after_s): a flood cannot keep robots out
max_pending_per_address: 16  # ... and at most this many from one address (a newcomer over it closes its own
                             #   address's longest-waiting); <= max_pending
hello_timeout_s: 2.0         # a connection that opens no session within this long gets hello_timeout and is closed
max_queue_frames: 64         # per session; when the server falls behind the oldest frame is dropped (counted)
max_message_bytes: 2097152   # larger messages get too_large (4x larger ones are cut by the transport)
idle_timeout_s: 60.0         # a session silent this long is closed and its memory freed
max_image_pixels: 65536      # frames are stored at most this many pixels (256 x 256), larger cameras downscaled
                             #   as they are decoded (aspect kept; welcome.frame_size says the size): the vlm
                             #   and tiny_clip resize every frame to their image_size (224 px at paper scale)
max_session_bytes: 268435456 # 256 MiB per session: queued frames, the frames the loop keeps, the memory's state
                             #   and the policy's caches for the episode; beyond it the oldest queued frames are
                             #   dropped, then frames get over_budget
max_bytes: 536870912         # 512 MiB for all sessions together; detached sessions are evicted (longest silent
                             #   first) before a live robot's frame gets over_budget
transport_queue: 16          # incoming messages the websocket buffers per connection (at most max_sessions +
                             #   max_pending connections; task=serve prints the bytes this allows)
prepare: true                # between acts, the policy encodes the frames that arrived (the packed vlm: their keys
                             #   and values), so an act computes only its answer; false: all of it at the act
checkpoint: null             # a trained policy folder; null: the pipeline's cached SFT / ECF artifact (as task=eval)
encode_frames: true          # encode each frame with the pipeline's encoder (false: memories that read no embeddings)
