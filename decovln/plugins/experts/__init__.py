"""Expert plugins (``EXPERTS`` registry): oracle actions from any state of an episode."""
