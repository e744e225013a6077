"""The timing an estimate projects from: one slow block does not move it."""
import time

from gyre_trainer.experiments.estimate import BLOCK, median_block_seconds


def test_a_slow_block_does_not_move_the_median_and_every_call_runs():
    calls = []

    def run_one(i: int) -> None:
        calls.append(i)
        if i == 1:
            time.sleep(0.3)  # another process's burst, in the first block

    seconds = median_block_seconds(run_one, 3 * BLOCK + 2, lambda: None)
    assert calls == list(range(3 * BLOCK + 2))
    assert seconds < 0.01  # the slow block's 0.3 / BLOCK s per call is not the median
