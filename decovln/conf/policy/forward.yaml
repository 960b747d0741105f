name: forward
turn: left
chunk_size: 4
# STOP once t >= stop_after steps; null = never stop (episode ends at the step limit)
stop_after: null
