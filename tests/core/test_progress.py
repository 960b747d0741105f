"""Progress bars: the rate a finished bar shows is the task's mean, not a recent window's; the
hub's and transformers' own bars stay silent under ours."""

import os
import subprocess
import sys

import pytest
from rich.progress import Progress

from decovln.core.progress import RateColumn


def test_finished_rate_is_the_mean_over_the_task():
    progress = Progress(RateColumn("batch"), auto_refresh=False)
    task_id = progress.add_task("work", total=10, start=False)
    task = progress.tasks[0]
    task.start_time = 0.0
    # nine items in a burst at the very end of a 9-second task, the last one just after
    for t, n in ((8.99, 9), (9.0, 1)):
        progress.get_time = lambda t=t: t
        progress.advance(task_id, n)
    task.stop_time = 9.0
    assert task.finished
    assert str(RateColumn("batch").render(task)) == "1.1 batch/s"   # 10 items / 9 s
    assert task.finished_speed and task.finished_speed > 100        # rich's window speed overstates it


LOAD_A_MODEL = """
{first}
import tempfile
from transformers import CLIPConfig, CLIPModel
with tempfile.TemporaryDirectory() as d:
    config = CLIPConfig(text_config=dict(hidden_size=8, intermediate_size=8, num_hidden_layers=1, num_attention_heads=1),
                        vision_config=dict(hidden_size=8, intermediate_size=8, num_hidden_layers=1, num_attention_heads=1,
                                           image_size=16, patch_size=8), projection_dim=8)
    CLIPModel(config).save_pretrained(d)
    CLIPModel.from_pretrained(d)
"""


@pytest.mark.parametrize("first", ["import decovln", "import transformers, huggingface_hub; import decovln"])
def test_loading_weights_shows_no_third_party_bar(first):
    env = {k: v for k, v in os.environ.items() if k != "HF_HUB_DISABLE_PROGRESS_BARS"}
    out = subprocess.run([sys.executable, "-c", LOAD_A_MODEL.format(first=first)], capture_output=True, text=True,
                         env=env, check=True)
    assert "Loading weights" not in out.stderr + out.stdout


def test_the_third_party_bar_is_kept_when_asked_for():
    env = {**os.environ, "HF_HUB_DISABLE_PROGRESS_BARS": "0"}
    out = subprocess.run([sys.executable, "-c", LOAD_A_MODEL.format(first="import decovln")], capture_output=True,
                         text=True, env=env, check=True)
    assert "Loading weights" in out.stderr  # what the tests above would see if the silencing failed
