# The policy server for robots: websockets + msgpack on ws://serve.host:serve.port (options: the `serve` group).
name: serve
