"""The evaluate reader and the spread over training seeds from real manifest layouts."""

import json

import pytest

from benchmarks.evaluate_seeds import main
from stages.evaluate.reader import evaluation_records


def _root(tmp_path, name, rates):
    """A data root with one evaluate shard per rate: closed_loop on object a, friction A."""
    for s, rate in enumerate(rates):
        shard = tmp_path / name / "evaluate" / f"shard-{s:05d}"
        shard.mkdir(parents=True)
        recs = [
            {
                "method": "closed_loop",
                "friction": "A",
                "bin": 0,
                "object_id": "a",
                "distance_bin": 0,
                "success": j < rate * 10,
                "completion_time": 1.0,
                "position_error": 0.0,
                "yaw_error": 0.0,
            }
            for j in range(10)
        ]
        summary = {
            "records": recs,
            "methods": ["closed_loop"],
            "yaw_bins": [0.0, 30.0],
            "distance_bins": [0.0, 0.15],
            "split": "test",
        }
        (shard / "manifest.json").write_text(json.dumps({"summary": summary}))
    return tmp_path / name


def test_records_are_gathered_over_shards_and_pooled_over_seeds(tmp_path, capsys):
    root = _root(tmp_path, "s0", [0.2, 0.4])
    ev = evaluation_records(sorted((root / "evaluate").glob("shard-*")))
    assert len(ev.records) == 20 and ev.split == "test" and ev.distance_bins == [0.0, 0.15]
    with pytest.raises(FileNotFoundError, match="no manifest.json"):
        evaluation_records([tmp_path])
    roots = [str(_root(tmp_path, f"s{k}", [r])) for k, r in ((1, 0.5), (2, 0.7), (3, 0.9))]
    out = tmp_path / "spread.json"
    assert main([*roots, "--json", str(out)]) == 0
    assert "| closed_loop | 70 ± 20 (n=3) |" in capsys.readouterr().out
    assert json.loads(out.read_text())["methods"]["closed_loop"]["success_rate"]["n"] == 3
    assert main(roots[:2]) == 2  # fewer than 3 seeds: a one-line error
    assert "needs >= 3 seeds" in capsys.readouterr().err
