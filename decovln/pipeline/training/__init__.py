"""Training. The policy's, generic over ``TrainablePolicy``: augmentations (``augment``), data
(``data``), the Lightning module (``module``), ``fit`` (``fit``), the distributed strategy and its
memory plan (``strategy``, ``plan``) and the held-out input ablation of an SFT
(``held_out_ablation``). The encoder's pretraining on (frame, caption) pairs: ``encoder``."""
