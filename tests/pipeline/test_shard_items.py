"""Item attempts that a retrying executor runs (RetryableItemTask): private dirs, then moved."""

from pipeline.config import build_config
from pipeline.failures import ItemFailure
from pipeline.registry import get_stage
from pipeline.shard_items import ATTEMPTS_DIR, ItemTask


def _task(toy, tmp_path, **cfg):
    stage = get_stage("toy_numbers")
    base = {
        "cfg": build_config(stage.config, cfg, "toy_numbers"),
        "out_dir": tmp_path,
        "upstream": {},
        "cache_dir": None,
        "repo_root": tmp_path,
        "stage_code": "code-1",
    }
    return ItemTask("toy_numbers", base)


def test_an_attempt_writes_privately_and_its_files_land_where_a_plain_run_puts_them(toy, tmp_path):
    plain, retry = tmp_path / "plain", tmp_path / "retry"
    plain.mkdir(), retry.mkdir()
    a, _ = _task(toy, plain)((3, "item-3"))
    task = _task(toy, retry).retryable()
    b, _ = task((3, "item-3"))
    assert a == b
    assert list((retry / ATTEMPTS_DIR).iterdir()) == []  # the attempt's own dir is gone
    task.discard_attempts()
    files = sorted(p.relative_to(plain) for p in plain.rglob("*"))
    assert files == sorted(p.relative_to(retry) for p in retry.rglob("*"))
    for f in files:
        if (plain / f).is_file():
            assert (plain / f).read_bytes() == (retry / f).read_bytes()


def test_a_killed_attempts_leftovers_are_replaced_by_the_retry_and_discarded(toy, tmp_path):
    task = _task(toy, tmp_path).retryable()
    # what an attempt killed mid-item leaves: its private dir, and a half-moved file
    dead = tmp_path / ATTEMPTS_DIR / "3-dead"
    (dead / "items").mkdir(parents=True)
    (dead / "items" / "item-3.txt").write_text("partial")
    (tmp_path / "items").mkdir()
    (tmp_path / "items" / "item-3.code").write_text("half written")
    result, _ = task((3, "item-3"))
    assert result.accepted
    assert (tmp_path / "items" / "item-3.code").read_text() == "code-1"
    assert float((tmp_path / "items" / "item-3.txt").read_text()) == result.payload
    task.discard_attempts()
    assert not (tmp_path / ATTEMPTS_DIR).exists()


def test_an_item_that_raises_is_still_a_rejection_and_moves_nothing_half_done(toy, tmp_path):
    result, _ = _task(toy, tmp_path, fail_on=2).retryable()((2, "item-2"))
    assert isinstance(result, ItemFailure) and "bad input on purpose" in result.reason
    assert not (tmp_path / "items").exists()
