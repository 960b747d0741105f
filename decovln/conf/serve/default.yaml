# The policy server (task=serve, and task=robot robot.server=inprocess). A host other than loopback
# needs a token, shared with the robots (robot.token); set it via DECOVLN_SERVE_TOKEN to keep it off
# the command line.
host: 127.0.0.1
port: 8765
token: ${oc.env:DECOVLN_SERVE_TOKEN,null}
max_sessions: 4              # robots served at once; one more gets too_many_sessions
max_queue_frames: 64         # per session; when the server falls behind the oldest frame is dropped (counted)
max_message_bytes: 2097152   # larger messages get too_large (4x larger ones are cut by the transport)
idle_timeout_s: 60.0         # a session silent this long is closed and its memory freed
transport_queue: 32          # incoming messages the websocket buffers per connection
checkpoint: null             # a trained policy folder; null: the pipeline's cached SFT / ECF artifact (as task=eval)
encode_frames: true          # encode each frame with the pipeline's encoder (false: memories that read no embeddings)
