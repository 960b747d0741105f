# Generate the episodes of every split of `dataset` (VLN-CE json.gz + expert _gt.json.gz) into the cache.
name: generate
