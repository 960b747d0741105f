# The K newest frames before the recent window.
name: recent
k: 8
recent_window: 4
