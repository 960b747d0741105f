"""Progress bars: the rate a finished bar shows is the task's mean, not a recent window's."""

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
