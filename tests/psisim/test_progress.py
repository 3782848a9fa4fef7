"""Progress off a terminal: a line every 10% or 30 s with the rate and the time left, nothing
before the first unit of work (issue 17)."""

import io

from psisim.progress import Progress


class _Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_off_a_terminal_a_line_every_tenth_with_rate_and_time_left():
    stream, clock = io.StringIO(), _Clock()
    progress = Progress(1000, "keck2 keck-validation", "step", 1e-3, stream=stream, clock=clock)
    assert stream.getvalue() == ""  # nothing before the first step
    progress.update(0)  # a new run: 0 steps done before
    for _ in range(1000):
        clock.now += 0.01  # 100 steps/s
        progress.update(1)
    progress.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 10
    assert lines[0] == (
        "keck2 keck-validation: 100/1,000 steps (10%), 0.1 s simulated, 100 steps/s, 9 s left"
    )
    assert lines[-1].startswith("keck2 keck-validation: 1,000/1,000 steps (100%), 1 s simulated")
    assert lines[-1].endswith("0 s left")


def test_a_resumed_run_counts_its_rate_from_where_it_resumed():
    stream, clock = io.StringIO(), _Clock()
    progress = Progress(1000, "run", stream=stream, clock=clock)
    progress.update(500)  # resumed at step 500
    for _ in range(100):
        clock.now += 0.5
        progress.update(1)
    line = stream.getvalue().splitlines()[0]
    assert line == "run: 560/1,000 steps (56%), 2 steps/s, 220 s left"  # the 30 s line


def test_a_reused_calibration_prints_nothing():
    stream = io.StringIO()
    progress = Progress(None, "calibration", "actuator", stream=stream, clock=_Clock())
    progress.close()
    assert stream.getvalue() == ""


def test_unknown_totals_get_a_line_every_30_s():
    stream, clock = io.StringIO(), _Clock()
    progress = Progress(None, "calibration", "actuator", stream=stream, clock=clock)
    for _ in range(100):
        clock.now += 1.0
        progress.update(4)
    progress.close()
    lines = stream.getvalue().splitlines()
    assert lines[0] == "calibration: 124 actuators, 4 actuators/s"
    assert len(lines) == 4  # at 30, 60 and 90 s, and the end


def test_one_estimate_line_timed_after_the_warm_up():
    """The first steps compile and plan (slow); the estimate times the steps after them."""
    stream, clock = io.StringIO(), _Clock()
    progress = Progress(10_000, "run", stream=stream, clock=clock, estimate_after=10)
    progress.update(0)
    for step in range(100):
        clock.now += 5.0 if step < 5 else 0.2  # five slow warm-up steps, then 0.2 s a step
        progress.update(1)
    estimates = [line for line in stream.getvalue().splitlines() if ": estimate: " in line]
    assert len(estimates) == 1
    assert estimates[0].startswith("run: estimate: 0.2 s a step (timed over 10 steps after 10)")
    assert "about 33 min left" in estimates[0]  # 9,980 steps x 0.2 s
