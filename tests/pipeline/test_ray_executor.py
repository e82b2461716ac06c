"""The Ray executor on a real two-node Ray cluster on loopback (tests/pipeline/ray_cluster.py).

Stages run through the CLI (``--executor ray``) as a separate driver process, as on a cluster;
their shards must be byte-identical (same artifact ids) to a serial and a local-pool run, also
when a worker process is killed, a node is lost or the driver is killed mid-run. Skipped, with a
message, when ray is not installed (the ``[ray]`` extra).
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from pipeline import artifacts
from pipeline.errors import UsageError
from pipeline.executors import LocalExecutor, SerialExecutor
from pipeline.runner import RunSpec, run_stage
from tests.pipeline.ray_cluster import LoopbackCluster, is_loopback
from tests.settings import fast

REPO = Path(__file__).resolve().parents[2]
TOY = "tests.pipeline.toy_stages"

# not imported here: the cluster sets Ray's environment before ray is first imported
HAVE_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(
    not HAVE_RAY, reason="ray is not installed (pip install -e '.[ray]'): Ray executor untested"
)


def cli(*args, env=None, stages=TOY, timeout=300):
    if env is None:  # no cluster: whatever RAY_ADDRESS this shell has is not the test's
        env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env = dict(env)
    if stages:
        env["DEXFORGE_STAGES"] = stages
    else:
        env.pop("DEXFORGE_STAGES", None)
    cmd = [sys.executable, "-m", "pipeline.stage", *args]
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)


def popen(*args, env, stages=TOY):
    env = {**env, "DEXFORGE_STAGES": stages} if stages else env
    cmd = [sys.executable, "-m", "pipeline.stage", *args]
    return subprocess.Popen(
        cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def ids(data: Path, stage: str) -> dict[int, str]:
    """Artifact id per shard index of a verified stage tree."""
    return {
        m["shard"]["index"]: m["artifact_id"]
        for m in artifacts.verify_tree(data / stage)
        if m["stage"] == stage
    }


def write_params(path: Path, sections: dict) -> Path:
    path.write_text(yaml.safe_dump(sections, sort_keys=False))
    return path


def in_process(sections: dict, stage: str, data: Path, executor) -> dict[int, str]:
    with executor:
        run_stage(RunSpec(stage, sections, data, REPO), executor)
    return ids(data, stage)


TOY_SECTIONS = {
    "toy_numbers": {
        "n_items": 10,
        "num_shards": 3,
        "reject_every": 4,
        "fail_on": 5,
        "cached": True,
    },
    "toy_total": {},
}


# ---- without a cluster --------------------------------------------------------------------


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--executor", "ray"],
            "--executor ray needs a cluster: --address HOST:PORT or RAY_ADDRESS",
        ),
        (["--address", "127.0.0.1:6379"], "--address is for --executor ray"),
        (["--executor", "ray", "--address", "nonsense"], "--address 'nonsense' is not HOST:PORT"),
        (
            ["--executor", "ray", "--address", "127.0.0.1:9"],
            "no Ray cluster answers at 127.0.0.1:9",
        ),
    ],
)
def test_bad_cluster_arguments_are_one_line_usage_errors(toy, tmp_path, args, message):
    if "127.0.0.1:9" in args and not HAVE_RAY:
        message = "--executor ray needs the ray package"
    data = tmp_path / "data"
    out = cli("toy_numbers", "--params", str(toy), "--data", str(data), *args)
    assert out.returncode == 2, out.stderr
    assert message in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert not (data / "toy_numbers").exists()


def test_without_the_ray_package_the_error_names_the_extra(monkeypatch):
    from pipeline import ray_executor

    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` sees when not installed
    with pytest.raises(UsageError, match=r"install the extra: pip install -e '\.\[ray\]'"):
        ray_executor.RayExecutor(None, "127.0.0.1:6379")


def test_task_options_carry_the_items_resources_and_bounded_retries():
    from pipeline.ray_executor import MAX_RETRIES, task_options

    assert task_options(None) == {
        "num_cpus": 1.0,
        "num_gpus": 0.0,
        "max_retries": MAX_RETRIES,
        "retry_exceptions": False,
    }
    opts = task_options({"CPU": 4, "GPU": 1, "big_memory": 2})
    assert (opts["num_cpus"], opts["num_gpus"], opts["resources"]) == (
        4.0,
        1.0,
        {"big_memory": 2.0},
    )
    assert 0 < MAX_RETRIES <= 5


# ---- on a two-node loopback cluster -----------------------------------------------------


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    if not HAVE_RAY:
        pytest.skip("ray is not installed (pip install -e '.[ray]'): Ray executor untested")
    c = LoopbackCluster(tmp_path_factory.mktemp("ray"), nodes=2, cpus=1).start()
    yield c
    leaked = c.stop()
    assert leaked == [], f"processes of the test cluster outlived it: {leaked}"


def on_ray(stage: str, params, data) -> tuple[str, ...]:
    """The CLI arguments that run ``stage`` through the Ray executor."""
    return (stage, "--executor", "ray", "--params", str(params), "--data", str(data))


@needs_ray
def test_a_stage_on_ray_is_byte_identical_to_serial_and_local_pool(toy, cluster, tmp_path):
    serial = in_process(TOY_SECTIONS, "toy_numbers", tmp_path / "serial", SerialExecutor())
    pool = in_process(TOY_SECTIONS, "toy_numbers", tmp_path / "pool", LocalExecutor(2))
    params = write_params(tmp_path / "params.yaml", TOY_SECTIONS)
    data = tmp_path / "ray"
    out = cli(*on_ray("toy_numbers", params, data), env=cluster.env())
    assert out.returncode == 0, out.stderr
    assert ids(data, "toy_numbers") == serial == pool and len(serial) == 3
    assert "shard 1 item 5: item-5: InputError: item-5: bad input on purpose" in out.stderr
    m = artifacts.verify_shard(data / "toy_numbers" / "shard-00001")
    assert m["failures"] == [{"index": 5, "key": "item-5", "reason": m["failures"][0]["reason"]}]
    assert m["rejected_by_reason"] == {"divisible": 1, "error: InputError": 1}
    assert not any(".attempts" in f for f in m["files"])
    events = [json.loads(x) for x in (data / "toy_numbers/shard-00001/events.jsonl").open()]
    assert [e["event"] for e in events] == ["start", "item", "rejected", "rejected", "end"]
    assert [e.get("index") for e in events[1:-1]] == [3, 4, 5]  # item order, once each
    assert (data / "toy_numbers/gathered").is_dir()
    # a downstream stage reads it through Ray too
    out = cli(*on_ray("toy_total", params, data), env=cluster.env())
    assert out.returncode == 0, out.stderr
    in_process(TOY_SECTIONS, "toy_total", tmp_path / "serial", SerialExecutor())
    assert ids(data, "toy_total") == ids(tmp_path / "serial", "toy_total")


@needs_ray
def test_an_item_asking_for_a_gpu_the_cluster_lacks_is_a_one_line_error(toy, cluster, tmp_path):
    params = write_params(tmp_path / "params.yaml", {"toy_numbers": {"n_items": 2, "gpus": 1}})
    data = tmp_path / "data"
    out = cli(*on_ray("toy_numbers", params, data), env=cluster.env())
    assert out.returncode == 2, out.stderr
    assert "an item needs {'GPU': 1.0} but the Ray cluster" in out.stderr
    assert not list((data / "toy_numbers").glob("shard-*"))


def _wait_for(predicate, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = predicate()
        if found:
            return found
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


@needs_ray
@pytest.mark.slow
def test_a_killed_driver_leaves_nothing_partial_and_the_rerun_resumes(toy, cluster, tmp_path):
    sections = {
        "toy_numbers": {
            "n_items": 9,
            "num_shards": 3,
            "sleep": 0.4,
            "costs": [3, 3, 3, 2, 2, 2, 1, 1, 1],
        }
    }
    serial = in_process(sections, "toy_numbers", tmp_path / "serial", SerialExecutor())
    params = write_params(tmp_path / "params.yaml", sections)
    data = tmp_path / "ray"
    args = on_ray("toy_numbers", params, data)
    driver = popen(*args, env=cluster.env())
    stage_root = data / "toy_numbers"
    # two shards run side by side (2 CPUs), the cheapest one waits: kill the driver once the
    # first one is published and the others are still computing
    _wait_for(lambda: list(stage_root.glob("shard-*")), 120, "a published shard")
    driver.send_signal(signal.SIGKILL)
    driver.communicate()
    published = sorted(stage_root.glob("shard-*"))
    assert 1 <= len(published) < 3
    for d in published:  # whatever is visible is complete
        assert artifacts.verify_shard(d)["artifact_id"] == serial[int(d.name.split("-")[1])]
    assert not (stage_root / "gathered").exists()
    out = cli(*args, env=cluster.env())
    assert out.returncode == 0, out.stderr
    assert out.stderr.count("up to date") == len(published)
    assert ids(data, "toy_numbers") == serial
    assert not [p for p in stage_root.iterdir() if p.name.startswith(".")]  # no temp dirs


@needs_ray
@pytest.mark.slow
def test_decompose_on_ray_with_a_worker_killed_matches_the_local_run(cluster, tmp_path):
    import stages.decompose.stage  # noqa: F401  (registers the stage in this process)

    sections = fast({"decompose": {"objects": ["box", "ball"], "num_shards": 2}})
    local = in_process(sections, "decompose", tmp_path / "local", SerialExecutor())
    params = write_params(tmp_path / "params.yaml", {"decompose": sections["decompose"]})
    data = tmp_path / "ray"
    driver = popen(
        *on_ray("decompose", params, data),
        env=cluster.env(),
        stages=None,
    )
    victim = _wait_for(cluster.task_processes, 120, "an item running on the cluster")[0]
    victim.send_signal(signal.SIGKILL)
    _, err = driver.communicate(timeout=300)
    assert driver.returncode == 0, err
    assert ids(data, "decompose") == local and len(local) == 2
    assert "item(s) failed" not in err


@needs_ray
@pytest.mark.slow
def test_a_killed_worker_and_a_lost_node_are_retried_same_ids_loopback_only(toy, cluster, tmp_path):
    sections = {"toy_numbers": {"n_items": 12, "num_shards": 2, "sleep": 0.4}}
    serial = in_process(sections, "toy_numbers", tmp_path / "serial", SerialExecutor())
    params = write_params(tmp_path / "params.yaml", sections)
    data = tmp_path / "ray"
    driver = popen(*on_ray("toy_numbers", params, data), env=cluster.env())
    victim = _wait_for(cluster.task_processes, 120, "an item running on the cluster")[0]
    # while it runs: every socket of the cluster and of the driver is on loopback
    listening = cluster.listening()
    assert {name for _, _, name in listening} >= {"gcs_server", "raylet"}
    assert [row for row in listening if not is_loopback(row[0])] == []
    victim.send_signal(signal.SIGKILL)  # a worker process lost mid-item
    _wait_for(
        lambda: [p for p in cluster.task_processes() if p.pid != victim.pid],
        60,
        "the items going on",
    )
    cluster.remove_node(cluster.workers[0])  # and a whole node
    _, err = driver.communicate(timeout=300)
    assert driver.returncode == 0, err
    assert ids(data, "toy_numbers") == serial
    for k in serial:  # every item logged once, in order, by the driver
        shard = data / "toy_numbers" / artifacts.shard_dir_name(k)
        idx = [json.loads(x).get("index") for x in (shard / "events.jsonl").open()][1:-1]
        assert idx == sorted(idx) and len(idx) == len(set(idx)) == 6
