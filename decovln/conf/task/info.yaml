# Print the composed config and every registered plugin per family.
name: info
