"""Progress within chunks (``map_chunks``' ``weights``, ``report_progress``): the bar moves as
the chunks report, sums to the weights, here and in worker processes, and changes no result."""

import numpy as np
import pytest

from swarm_env.run import workers


def _reporting(x: int) -> int:
    for _ in range(4):
        workers.report_progress(x / 4)
    return x * x


@pytest.mark.parametrize("n_workers", [1, 2])
@pytest.mark.parametrize("mapper", ["map_chunks", "map_all_chunks"])
def test_weighted_progress_sums_to_the_weights(n_workers, mapper, monkeypatch):
    monkeypatch.setattr(workers, "REPORT_EVERY", 0.0)  # every amount sent
    amounts = []
    chunks = [1, 2, 3, 4, 5]
    out = getattr(workers, mapper)(_reporting, chunks, n_workers, amounts.append, chunks)
    assert out == [x * x for x in chunks]
    assert sum(amounts) == pytest.approx(sum(chunks))
    if n_workers == 1:  # in this process every report arrives, before its chunk ends
        assert len(amounts) == 4 * len(chunks) and max(amounts) <= 5 / 4


def test_without_weights_progress_counts_chunks_and_reports_go_nowhere():
    done = []
    assert workers.map_chunks(_reporting, [1, 2], 1, done.append) == [1, 4]
    assert done == [1, 1]
    workers.report_progress(1.0)  # outside a map: nothing happens


def test_weights_must_match_the_chunks():
    with pytest.raises(ValueError, match="2 weights for 3 chunks"):
        workers.map_chunks(_reporting, [1, 2, 3], 1, lambda k: None, [1, 2])


def test_a_study_in_runs_gives_the_same_results(capsys):
    from baselines.experiments.study import run_topology_study
    from baselines.experiments.study_config import StudyConfig

    config = StudyConfig(runs=60, rounds=40, n_agents=6, groups=("sparse",))
    quiet = run_topology_study(config, workers=1, progress=False)
    shown = run_topology_study(config, workers=2, progress=True)
    assert np.array_equal(
        quiet["per_run"]["sparse"]["final_diameter"], shown["per_run"]["sparse"]["final_diameter"]
    )
    err = capsys.readouterr().err
    assert "60/60 [" in err and "run/s" in err  # whole runs, and a rate in runs
