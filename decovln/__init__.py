"""DecoVLN: streaming Vision-and-Language Navigation as a plugin-based experiment framework."""

import os
import sys

__version__ = "0.1.0"


def _quiet_hub_progress_bars() -> None:
    """Our own bars show progress; the hub's and transformers' ("Loading weights", downloads) would
    clutter them, in this process and in spawned workers. ``HF_HUB_DISABLE_PROGRESS_BARS=0`` keeps them."""
    if os.environ.setdefault("HF_HUB_DISABLE_PROGRESS_BARS", "1") != "1":
        return
    if "huggingface_hub" in sys.modules:  # imported before decovln: it read the variable already
        from huggingface_hub.utils import disable_progress_bars  # (a submodule the hub loads lazily)

        disable_progress_bars()
    if "transformers" in sys.modules:
        from transformers.utils import logging as transformers_logging

        transformers_logging.disable_progress_bar()


_quiet_hub_progress_bars()
