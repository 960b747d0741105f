"""Device–server deployment (DESIGN.md §8): the robot and the server run the one loop split in two.

``server`` (``task=serve``) holds one session per robot — its memory strategy, frame history and the
policy's cached frame tokens, built by ``engine`` from the same plugins and ``decovln.core.rollout``
steps as evaluation — and answers ``act`` requests with a chunk and its relative pose. ``robot``
(``task=robot``) drives a simulator in continuous time, streams its camera through ``client``'s
``Link`` and tracks each chunk's pose with ``controller``. ``protocol`` is the msgpack wire format;
``netem`` injects network delay; ``voice`` turns a WAV file into the instruction. ``stages`` holds the
two ``task=`` commands; ``assemble`` builds a server's parts from the pipeline's artifacts
(deployment depends on ``decovln.pipeline``, never the other way).
"""
