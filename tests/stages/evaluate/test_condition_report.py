"""The conditions' tables: each cell counts exactly its rollouts, from one shard or many."""

from stages.evaluate import condition_report as cr
from stages.evaluate.config import EvaluateConfig

CFG = EvaluateConfig(
    methods=("closed_loop", "no_shear", "open_loop"),
    episodes_per_cell=4,
    mass_scales=(1.0, 3.0),
    heavy_methods=("closed_loop", "no_shear"),
    heavy_episodes_per_cell=2,
    tactile_noise=(0.0, 0.1, 0.2),
    noise_methods=("closed_loop",),
    noise_episodes_per_cell=2,
)
OBJECTS = ("bowl", "mug")


def _grid():
    """4 episodes x 6 cells per method; episode j on object j mod 2; success iff j == 0, except
    open_loop (never)."""
    return [
        {
            "method": m,
            "friction": f,
            "bin": b,
            "episode": j,
            "object_id": OBJECTS[j % 2],
            "success": m != "open_loop" and j == 0,
        }
        for m in CFG.methods
        for f in "AB"
        for b in range(3)
        for j in range(4)
    ]


def _cond():
    rows = []
    for m in ("closed_loop", "no_shear"):  # heavy: every mug rollout succeeds, no bowl one
        rows += [
            {
                "method": m,
                "friction": f,
                "bin": b,
                "episode": j,
                "object_id": OBJECTS[j % 2],
                "success": j % 2 == 1,
                "mass_scale": 3.0,
                "tactile_noise": 0.0,
            }
            for f in "AB"
            for b in range(3)
            for j in range(2)
        ]
    for sigma, ok in ((0.1, True), (0.2, False)):
        rows += [
            {
                "method": "closed_loop",
                "friction": f,
                "bin": b,
                "episode": j,
                "object_id": OBJECTS[j % 2],
                "success": ok,
                "mass_scale": 1.0,
                "tactile_noise": sigma,
            }
            for f in "AB"
            for b in range(3)
            for j in range(2)
        ]
    return rows


def test_every_cell_counts_its_own_rollouts():
    s = cr.settings(CFG)
    m = cr.condition_metrics(_grid(), _cond(), s)
    heavy = m["heavy"]
    assert list(heavy) == list(CFG.methods)
    assert list(heavy["closed_loop"]) == ["bowl", "bowl x3", "mug", "mug x3", "all x1", "all x3"]
    bowl = heavy["closed_loop"]["bowl"]  # the grid's rollouts of the heavy tasks: j < 2
    assert (bowl["episodes"], bowl["successes"]) == (6, 6)
    mug = heavy["closed_loop"]["mug"]
    assert (mug["episodes"], mug["successes"]) == (6, 0)
    assert heavy["closed_loop"]["all x1"]["episodes"] == 12
    assert (heavy["no_shear"]["mug x3"]["episodes"], heavy["no_shear"]["mug x3"]["successes"]) == (
        6,
        6,
    )
    assert heavy["no_shear"]["bowl x3"]["successes"] == 0
    assert heavy["open_loop"]["bowl x3"]["episodes"] == 0  # not a heavy method: not run
    assert heavy["no_shear"]["all x3"]["success_ci95"] is not None
    curve = m["tactile_noise"]["closed_loop"]
    zero = curve["sigma"]["0"]  # the grid's rollouts of the noisy ones' tasks: episodes 0, 1
    assert (zero["episodes"], zero["successes"]) == (12, 6)
    assert curve["sigma"]["0.1"]["success_rate"] == 1.0 and curve["sigma"]["0.2"]["successes"] == 0
    assert (
        curve["objects"]["bowl"]["0"]["episodes"] == 6
        and curve["objects"]["mug"]["0"]["successes"] == 0
    )
    assert list(m["tactile_noise"]) == ["closed_loop"]
    # 3x: closed_loop and no_shear succeed alike, their intervals overlap
    assert m["targets"] == {"no_shear_below_closed_loop_heavy_x3": False}


def test_the_figures_do_not_depend_on_how_the_rollouts_are_split_into_shards():
    s = cr.settings(CFG)
    grid, cond = _grid(), _cond()
    one = cr.condition_metrics(grid, cond, s)
    # shards hold contiguous item ranges: the grid's, then the conditions'
    again = cr.condition_metrics(grid[:30] + grid[30:], cond[:7] + cond[7:], s)
    assert one == again


def test_the_tables_and_the_plot_rows():
    s = cr.settings(CFG)
    m = cr.condition_metrics(_grid(), _cond(), s)
    table = cr.ablation_markdown(m, s)
    head = next(line for line in table.splitlines() if line.startswith("| Method"))
    assert head == "| Method | bowl | bowl x3 | mug | mug x3 |"
    row = next(line for line in table.splitlines() if line.startswith("| no_shear |"))
    assert row == "| no_shear | 100 [61-100] n=6 | 0 [0-39] n=6 | 0 [0-39] n=6 | 100 [61-100] n=6 |"
    assert "| open_loop |" in table and "- (n=0)" in table
    noise = cr.noise_markdown(m, s)
    assert "| Method | sigma 0 | sigma 0.1 | sigma 0.2 |" in noise
    assert "| closed_loop, mug |" in noise  # several objects: a row each
    rows = cr.noise_plot_rows(m, s)
    assert rows == [
        {"sigma": 0.0, "closed_loop": 0.5},
        {"sigma": 0.1, "closed_loop": 1.0},
        {"sigma": 0.2, "closed_loop": 0.0},
    ]


def test_without_condition_runs_the_tables_keep_the_grids_columns():
    cfg = EvaluateConfig(
        methods=CFG.methods, episodes_per_cell=4, heavy_methods=(), tactile_noise=(0.0,)
    )
    s = cr.settings(cfg)
    m = cr.condition_metrics(_grid(), [], s)
    assert m["heavy"]["closed_loop"]["bowl"]["episodes"] == 6  # heavy_episodes_per_cell 1
    assert all(m["heavy"][k]["bowl x3"]["episodes"] == 0 for k in CFG.methods)
    assert list(m["tactile_noise"]["closed_loop"]["sigma"]) == ["0"] and m["targets"] == {}
