# Corrective fine-tuning of the SFT checkpoint (options: the `correction` and `ecf` groups).
name: ecf
