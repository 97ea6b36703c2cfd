"""The learner_speed benchmark runs, measures both paths and finds them identical."""

from __future__ import annotations

import json

from benchmarks.__main__ import main


def test_learner_speed_writes_both_paths(tmp_path):
    out = tmp_path / "speed"
    code = main(["learner_speed", "--learners", "zo,egreedy,random-search", "--sizes", "4", "--batches", "1,3",
                 "--episodes", "2", "--repeats", "1", "--out", str(out)])
    assert code == 0
    rows = json.loads((out / "learner_speed.json").read_text())["rows"]
    assert len(rows) == 6
    for row in rows:
        assert row["batched_ms_per_run_episode"] > 0 and row["reference_ms_per_run_episode"] > 0
        assert row["identical"] is True
        # random-search has no batched form: it runs alone in either path
        assert row["batched_form"] is (row["learner"] != "random-search")
