"""Per-step trace of composite rollouts of one pair and row (issue 28): where the held object is
lost, what it and the hand touch, the fixture joint, the palm and fingertips.

The runtime's rollouts (:func:`stages.compose.reader.run_composite`, the composite stage's code)
with a hook on every post-held step (``HeldSlots.on_step``) that records, per rollout and step:
the phase (transition / concurrent), the fixture joint, the object's displacement and rotation
from its held pose in the palm frame, every geom the object touches (hand geoms included) and
the fixture geoms the hand touches (by name), and the object, palm and fingertip positions and the
object's fixture contacts in the fixture frame. It prints each rollout's outcome and its last
steps, and writes the whole trace as JSON (``--out``). The rows and residuals are those of
``benchmarks.composite_rows`` (``--data``, ``--compose``); the seed is a development stream.

Usage::

    python -m benchmarks.composite_trace --data D --pair PickCan+OpenMicrowave --row Ours \
        --rollouts 4 --out trace.json
"""

import argparse
import collections
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import stages.compose.runtime as rt  # noqa: E402
from stages.compose.slots import HeldSlots  # noqa: E402

LOG = collections.defaultdict(list)


class Traced(HeldSlots):
    def __init__(self, *a, **k):
        k["on_step"] = self._trace
        super().__init__(*a, **k)

    def _trace(self, rows, phase, acts):
        pool, cs = self.pool, self.pool.cs
        m = cs.model
        for j, i in enumerate(rows):
            s = self.slots[i]
            d = pool.datas[i]
            disp, rot = pool.offsets(i)
            obj = []
            hand_fix = []
            for c in d.contact[: d.ncon]:
                g1, g2 = c.geom1, c.geom2
                o1, o2 = cs.object_geom[g1], cs.object_geom[g2]
                f1, f2 = cs.fixture_geom[g1], cs.fixture_geom[g2]
                if o1 != o2:
                    other = g2 if o1 else g1
                    obj.append(m.geom(other).name or f"g{other}")
                elif f1 != f2:
                    other = g2 if f1 else g1
                    fg = g1 if f1 else g2
                    hand_fix.append(f"{m.geom(fg).name}:{m.geom(other).name or other}")
            root = cs.fixture_root
            R = d.xmat[root].reshape(3, 3)
            objf = (R.T @ (d.xpos[cs.scene.object_body_id] - d.xpos[root])).round(3).tolist()
            palmf = (R.T @ (d.xpos[cs.scene.palm_body_id] - d.xpos[root])).round(3).tolist()
            tips = {}
            for nm in ("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal"):
                b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, nm)
                if b >= 0:
                    tips[nm[:2]] = (R.T @ (d.xpos[b] - d.xpos[root])).round(3).tolist()
            cpos = []
            for c in d.contact[: d.ncon]:
                o1, o2 = cs.object_geom[c.geom1], cs.object_geom[c.geom2]
                if o1 != o2 and (cs.fixture_geom[c.geom1] or cs.fixture_geom[c.geom2]):
                    cpos.append((R.T @ (c.pos - d.xpos[root])).round(3).tolist())
            wrist = d.qpos[cs.scene.wrist_qpos_adr][:3].copy()
            site = d.site_xpos[cs.fixture_site].copy()
            LOG[s.g].append(
                dict(
                    phase=phase,
                    t=s.t,
                    hinge=float(d.qpos[cs.fixture_qadr]),
                    disp=float(disp),
                    rot=float(rot),
                    obj=sorted(set(obj)),
                    hand_fix=sorted(set(hand_fix)),
                    wrist=wrist.round(3).tolist(),
                    site=site.round(3).tolist(),
                    objf=objf,
                    palmf=palmf,
                    tips=tips,
                    cpos=cpos[:2],
                    cmd_wrist=np.asarray(acts[j][:3]).round(3).tolist(),
                )
            )


def main():
    from compose_env import _world
    from composite_rows import _residuals

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--compose", type=Path)
    ap.add_argument("--pair", required=True)
    ap.add_argument("--row", default="Decomp.")
    ap.add_argument("--rollouts", type=int, default=8)
    ap.add_argument("--seed", type=int, default=777001)
    ap.add_argument("--out", type=Path, help="the whole trace as JSON")
    ap.add_argument("--view", default="measured", help="Task-B view: measured or commanded")
    a = ap.parse_args()
    rt.HeldSlots = Traced  # the runtime's slots with the recording hook
    world, pcfg = _world(a.data, a.pair)
    ta, tb = a.pair.split("+")
    kw = _residuals(a.data, a.compose or a.data, ta, tb, [a.row])[a.row]
    recs = rt.run_composite(
        world,
        a.row,
        range(a.rollouts),
        a.seed,
        pcfg,
        num_envs=4,
        transition_steps=25,
        task_b_view=a.view,
        **kw,
    )
    for r in recs:
        g = r["rollout"]
        tr = LOG[g]
        b = [x for x in tr if x["phase"] == "concurrent"]
        print(
            f"g={g} mode={r['failure_mode'] or 'success'} b_steps={r['task_b_steps']} "
            f"prog={r['task_b_progress']:.2f} maxhinge={max([x['hinge'] for x in b] or [0]):.3f} "
            f"touched={r['object_touched']}"
        )
        for x in tr[-6:]:
            print(
                f"   {x['phase'][:4]} t={x['t']:3d} hinge={x['hinge']:.3f} "
                f"disp={x['disp'] * 100:.1f}cm "
                f"rot={x['rot']:.2f} obj={x['obj']} handfix={x['hand_fix'][:4]} "
                f"objf={x['objf']} palmf={x['palmf']} cpos={x['cpos']} tips={x['tips']}"
            )
    if a.out is not None:
        a.out.write_text(json.dumps({str(k): v for k, v in LOG.items()}))


if __name__ == "__main__":
    main()
