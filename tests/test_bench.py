"""``orthodem bench``'s figures are a benchmark, not a test: here only that each figure is produced and printed."""

from orthodem.service.study.bench import STAGES, format_launches, format_row, measure


def test_kernel_figures_name_every_stage(device):
    row = measure(device, 1, 5, 3, answer=False)
    row.update(copy_bandwidth=1e10, peak_bandwidth=None)
    assert row["bonds"] == 3 * 5 * 5 * 4 and row["elements"] == 125
    assert list(row["stage_ms"]) == list(STAGES) and all(t > 0 for t in row["stage_ms"].values())
    text = format_row(row)
    assert all(name in text for name in STAGES) and "regular" in text


def test_launches_line_gives_the_running_share():
    line = format_launches({"launched_bond_steps": 4e9, "running_bond_steps": 1e9, "tail_s": 2.5})
    assert "4e+09 bond-steps launched for 1e+09 running (25 %)" in line and "2.50 s" in line
    assert format_launches({}) == ""


def test_processes_figure_counts_the_answers_bond_steps():
    """Tiny lattices (5 per side, 2 worlds, 2 processes): each figure is the worlds' bond-steps over
    the mean of its two timed runs, and every run gives the one-process answers."""
    from orthodem.service.study.bench import measure_processes

    row = measure_processes(5, 2, 2)
    assert row["same_answers"] and row["processes"] == 2 and row["worlds"] == 2
    for label in ("one", "all"):
        steps = row[f"{label}_bond_steps_per_s"] * row[f"{label}_s"] / (3 * 5 * 5 * 4)
        # a whole number of steps, of two worlds of at least 50 (a load ramp and its checks)
        assert steps >= 2 * 50 and abs(steps - round(steps)) < 1e-6
    assert row["speedup"] == row["all_bond_steps_per_s"] / row["one_bond_steps_per_s"]
