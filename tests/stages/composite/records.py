"""Hand-built composite rollout records for the composite tests."""

from __future__ import annotations


def rec(pair="GraspBall/OpenDoor", method="ours", init=True, trans=True, kept=True, b=True, **kw):
    return {
        "pair": pair,
        "method": method,
        "init_ok": init,
        "transition_ok": trans,
        "retained_throughout": kept,
        "task_b_success": b,
        **kw,
    }
