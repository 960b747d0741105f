# Expert demonstrations (options: the `collect` group).
name: collect
