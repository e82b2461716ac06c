"""Building, fitting and training the train stage's models (:mod:`stages.train.stage`'s work):
each model's training arrays from the upstream views (:func:`model_arrays`), its network and
training config (:func:`build_model`, :func:`train_config`), its resume key and trainer, the
forecast variants' TaFo-Net (:func:`forecaster`), and one model's whole training into a shard
(:func:`train_model`). Resume and the shared demonstrations: the stage module's docstring.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from stages.decompose.reader import object_dirs
from stages.policies import (
    ContactPolicy,
    ContactPolicyConfig,
    DexMoveConfig,
    DexMovePolicy,
    PolicyModel,
    TaFoNet,
    TaFoNetConfig,
    TrainConfig,
    Trainer,
    save_checkpoint,
)
from stages.policies.common import config_to_dict
from stages.policies.training import lr_at
from stages.sim.hand_spec import load_hand_spec
from stages.sim.scene_config import scene_from_config
from stages.train import dagger, data, demos
from stages.train.clouds import CloudSource
from stages.train.config import DEXMOVE_VARIANTS, FORECAST_VARIANTS, MODELS, TrainStageConfig
from stages.train.expert import expert_placements
from stages.train.forecasts import desired_force_dropout, forecast_desired_forces
from stages.train.opening import weight_openings
from stages.train.reader import held_out

__all__ = [
    "MODELS_DIR",
    "PLOTS_DIR",
    "build_model",
    "forecaster",
    "loss_curve",
    "model_arrays",
    "scene_wrist_origin",
    "train_config",
    "train_model",
]

MODELS_DIR = "models"
PLOTS_DIR = "plots"


def build_model(
    name: str,
    cfg: TrainStageConfig,
    hand: str,
    wrist_origin: Sequence[float] = (0.0, 0.0, 0.0),
) -> PolicyModel:
    """An untrained network ``name`` of ``cfg`` for the hand ``hand``; ``wrist_origin`` is the
    scene's wrist position at zero action [m] (DexMove's object frame needs it)."""
    spec = load_hand_spec(hand)
    n_fingers, n_joints = len(spec.fingers), len(spec.finger_joints)
    if name.startswith("tafonet"):
        s = cfg.tafonet
        config = TaFoNetConfig(
            n_fingers=n_fingers,
            n_markers=spec.pad.n_markers,
            history=cfg.history,
            future=cfg.future,
            d_model=s.d_model,
            n_heads=s.n_heads,
            spatial_dim=s.spatial_dim,
            spatial_heads=s.spatial_heads,
            spatial_layers=s.spatial_layers,
            fusion_layers=s.fusion_layers,
            cross_finger=name != "tafonet_no_cross",
            use_shear=name != "tafonet_no_shear",
            init_seed=cfg.seed,
        )
        return TaFoNet(config, spec.pad.marker_positions()[:, :2])
    if name in DEXMOVE_VARIANTS:
        s = cfg.dexmove
        return DexMovePolicy(
            DexMoveConfig(
                n_joints=n_joints,
                n_fingers=n_fingers,
                history=cfg.history,
                future=cfg.future,
                d_model=s.d_model,
                n_heads=s.n_heads,
                encoder_layers=s.encoder_layers,
                decoder_layers=s.decoder_layers,
                sampler_steps=s.sampler_steps,
                init_seed=cfg.seed,
                object_frame=s.object_frame,
                wrist_rotation=s.wrist_rotation,
                hand_history=s.hand_history,
                wrist_origin=tuple(float(x) for x in wrist_origin),
                history_noise=s.history_noise,
                **DEXMOVE_VARIANTS[name],
            )
        )
    if name == "contact":
        s = cfg.contact
        return ContactPolicy(
            ContactPolicyConfig(
                n_points=s.n_points,
                n_joints=n_joints,
                point_width=s.point_width,
                d_model=s.d_model,
                n_blocks=s.n_blocks,
                sampler_steps=s.sampler_steps,
                init_seed=cfg.seed,
                anchor=s.anchor,
                frame=s.frame,
                score_weight=s.score_weight,
                wrist_origin=tuple(float(x) for x in wrist_origin),
            )
        )
    raise ValueError(f"unknown model {name!r}; valid models: {list(MODELS)}")


def train_config(name: str, cfg: TrainStageConfig) -> TrainConfig:
    """The training-loop parameters of model ``name``."""
    dexmove = name in DEXMOVE_VARIANTS
    s = cfg.contact if name == "contact" else cfg.dexmove if dexmove else cfg.tafonet
    return TrainConfig(
        steps=s.steps,
        batch_size=s.batch_size,
        lr=s.lr,
        schedule="cosine",
        warmup_steps=min(20, s.steps // 10),
        seed=cfg.seed,
        checkpoint_every=cfg.checkpoint_every,
        log_every=0,
    )


def scene_wrist_origin(upstream: Mapping[str, Any]) -> np.ndarray:
    """The scene's wrist position at zero wrist action [m] (the same for every object).  # (3,)"""
    objects = object_dirs(upstream["decompose"].shard_dirs)
    first = objects[sorted(objects)[0]] / "object.xml"
    return np.asarray(scene_from_config(upstream["contacts"].config, first).hand_pos, float)


def model_arrays(
    name: str,
    cfg: TrainStageConfig,
    upstream: Mapping[str, Any],
    cache_dir: Path | None = None,
    tafonet: TaFoNet | None = None,
) -> dict[str, Any]:
    """Training arrays of model ``name`` from the upstream views (``cache_dir``: where the
    demonstrations are shared, :func:`~stages.train.demos.dexmove_demos`). Scaled variants of
    a held-out object (``decompose.scales``) are held out with it. A forecast variant
    (``FORECAST_VARIANTS``) needs ``tafonet``, the trained TaFo-Net whose forecasts are its
    desired forces (:func:`forecaster`)."""
    if (name in FORECAST_VARIANTS) != (tafonet is not None):
        need = "needs" if name in FORECAST_VARIANTS else "takes no"
        raise ValueError(f"model {name!r} {need} a trained TaFo-Net for its desired forces")
    held = held_out(upstream)
    if name == "contact":
        contacts = upstream["contacts"]
        objects = object_dirs(upstream["decompose"].shard_dirs)
        hand_pos = scene_wrist_origin(upstream) if cfg.contact.rotations > 1 else None
        c = cfg.contact
        clouds = CloudSource(
            objects, c.n_points, contacts.config.table.height, c.cloud, c.cloud_noise, cfg.seed
        )
        expert = expert_placements(
            objects,
            contacts.config,
            contacts.shard_dirs,
            held,
            cfg.contact.expert_placements,
            cfg.contact.n_points,
            cfg.seed,
            cfg.contact.expert_grasps,
            clouds,
        )
        skip = (*held, *expert.objects)
        if expert.objects and all(o in skip for o in objects):  # every one pinched: no pushes
            return {"points": expert.points, "goal": expert.goal, "hand": expert.hand}
        arr = data.contact_arrays(
            upstream["synthesize"].shard_dirs,
            contacts.shard_dirs,
            objects,
            skip,
            data.ContactSampling(
                cfg.contact.n_points,
                contacts.config.table.height,
                cfg.contact.rotations,
                hand_pos,
                all_push_configs=cfg.contact.all_push_configs,
                push_distance=upstream["synthesize"].config.distance,
                clouds=clouds if c.cloud == "observed" else None,
            ),
        )
        return {
            "points": np.concatenate([arr.points, expert.points]),
            "goal": np.concatenate([arr.goal, expert.goal]),
            "hand": np.concatenate([arr.hand, expert.hand.reshape(-1, arr.hand.shape[1])]),
        }
    seq = data.load_sequences(upstream["synthesize"].shard_dirs, held, cfg.history, cfg.future)
    dexmove = name in DEXMOVE_VARIANTS
    with_demos = cfg.dexmove.demos_per_object and (dexmove or cfg.tafonet.demos)
    if with_demos:
        demo = demos.dexmove_demos(cfg, upstream, cache_dir)
        seq = demos.merge_demos(seq, demo, cfg.history, cfg.future)
        if dexmove:
            d = cfg.dexmove
            seq = weight_openings(
                seq, demo.lengths, cfg.history, d.opening_frames, d.opening_weight
            )
    if dexmove:
        arr = data.dexmove_arrays(seq, cfg.history)
        if tafonet is not None:
            arr["desired_forces"] = forecast_desired_forces(tafonet, seq, cfg.history)
        if cfg.dexmove.rotations > 1:
            arr = data.with_rotations(arr, cfg.dexmove.rotations, scene_wrist_origin(upstream))
        return arr
    return data.tafonet_arrays(seq, cfg.history)


def _resume_key(
    name: str, model: PolicyModel, tc: TrainConfig, upstream: Mapping, cfg: TrainStageConfig
) -> str:
    """Key of a model's resume checkpoints: everything its weights depend on."""
    # the params that shape the model's training arrays (its own section: rotations,
    # demonstrations, all_push_configs, ...; held-out objects, windows); another model's
    # section does not, so retuning one model keeps the others' checkpoints. TaFo-Net trains
    # on DexMove's demonstrations, so their key (the params and upstream artifacts that shape
    # them) is part of its key, and the rest of DexMove's section (its network, its steps) not.
    if name == "contact":
        section: Any = config_to_dict(cfg.contact)
    elif (
        name in DEXMOVE_VARIANTS
    ):  # the DAgger round keys its own files (:func:`dagger.dagger_round`)
        mine = {
            k: v for k, v in config_to_dict(cfg.dexmove).items() if k not in dagger.DAGGER_PARAMS
        }
        section = [mine, cfg.tafonet.demos]
        if name in FORECAST_VARIANTS:  # its desired forces: everything its TaFo-Net's depend on
            tafo = FORECAST_VARIANTS[name]
            section.append(_tafonet_key(tafo, cfg, upstream))
    elif cfg.tafonet.demos and cfg.dexmove.demos_per_object:
        section = ["demos", demos.demos_key(cfg, upstream)]
    else:
        section = None
    arrays = [
        section,
        list(held_out(upstream)),
        cfg.history,
        cfg.future,
    ]
    ids = [
        m.get("artifact_id")
        for dep in ("decompose", "contacts", "synthesize")
        for m in upstream[dep].manifests
    ]
    fixed = {k: v for k, v in config_to_dict(tc).items() if k != "checkpoint_every"}
    text = json.dumps(
        [name, config_to_dict(model.config), fixed, ids, arrays, torch.get_num_threads()],
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _trainer(
    name: str,
    cfg: TrainStageConfig,
    upstream: Mapping,
    cache_dir: Path | None,
    arrays: Mapping[str, np.ndarray],
    folder: str | None = None,
    dropout: Any = None,
) -> tuple[PolicyModel, TrainConfig, Path | None, Trainer]:
    """Model ``name`` with its normalization fitted on ``arrays``, its training config, its
    resume root (``resume/<key>/<folder or name>``) and its trainer (``dropout``: the batch
    transform, :func:`~stages.train.forecasts.desired_force_dropout`)."""
    model = build_model(name, cfg, upstream["contacts"].config.hand, scene_wrist_origin(upstream))
    model.fit_normalization(arrays)
    tc = train_config(name, cfg)
    root = None
    if cache_dir is not None:
        key = _resume_key(name, model, tc, upstream, cfg)
        root = cache_dir / "resume" / key / (folder or name)
    if root is None and tc.checkpoint_every:
        tc = TrainConfig(**{**config_to_dict(tc), "checkpoint_every": 0})
    return model, tc, root, Trainer(model, arrays, tc, root, transform=dropout)


def _tafonet_key(name: str, cfg: TrainStageConfig, upstream: Mapping) -> str:
    """The resume key of TaFo-Net ``name`` (its weights' inputs), without its arrays."""
    model = build_model(name, cfg, upstream["contacts"].config.hand)
    return _resume_key(name, model, train_config(name, cfg), upstream, cfg)


def forecaster(
    variant: str, cfg: TrainStageConfig, upstream: Mapping, cache_dir: Path | None
) -> TaFoNet:
    """The trained TaFo-Net whose forecasts are forecast variant ``variant``'s desired forces:
    ``FORECAST_VARIANTS[variant]`` trained exactly as its own work item trains it (the same
    arrays, section, seed and threads, so the same weights), in eval mode. Its resume
    checkpoints are the variant's own (``<tafonet>.for-<variant>``): two shards never write one
    folder."""
    name = FORECAST_VARIANTS[variant]
    arrays = model_arrays(name, cfg, upstream, cache_dir)
    model, _, _, trainer = _trainer(name, cfg, upstream, cache_dir, arrays, f"{name}.for-{variant}")
    trainer.resume()
    trainer.run()
    return model.eval()  # type: ignore[return-value]


def loss_curve(losses: Sequence[float], tc: TrainConfig, every: int) -> list[dict[str, float]]:
    """Loss averaged over each block of ``every`` steps, with the lr of its last step."""
    out = []
    for end in range(every, len(losses) + 1, every):
        block = losses[end - every : end]
        out.append({"step": end, "loss": sum(block) / len(block), "lr": lr_at(tc, end - 1)})
    if len(losses) % every:
        block = losses[len(losses) - len(losses) % every :]
        out.append(
            {"step": len(losses), "loss": sum(block) / len(block), "lr": lr_at(tc, len(losses) - 1)}
        )
    return out


def train_model(
    name: str, cfg: TrainStageConfig, upstream: Mapping, out_dir: Path, cache_dir: Path | None
) -> dict[str, Any]:
    """Train one model, write its checkpoint and loss curve under ``out_dir``; its metrics."""
    torch.set_num_threads(cfg.threads)
    tafonet = forecaster(name, cfg, upstream, cache_dir) if name in FORECAST_VARIANTS else None
    arrays = model_arrays(name, cfg, upstream, cache_dir, tafonet)
    dropout = None if tafonet is None else desired_force_dropout(cfg.dexmove.forecast_dropout)
    model, tc, root, trainer = _trainer(name, cfg, upstream, cache_dir, arrays, dropout=dropout)
    resumed = trainer.resume()
    resumed_step = trainer.step if resumed else 0
    result = trainer.run()
    losses, steps, extra = list(result.losses), int(result.step), {}
    if name in DEXMOVE_VARIANTS and cfg.dexmove.dagger_per_object:
        hand_pos = scene_wrist_origin(upstream)
        arrays, more, extra = dagger.dagger_round(model, arrays, cfg, upstream, tc, root, hand_pos)  # type: ignore[arg-type]
        losses, steps = losses + list(more.losses), steps + int(more.step)
        tc = TrainConfig(**{**config_to_dict(tc), "steps": steps})  # the curve's lr axis
    n = len(next(iter(arrays.values())))
    tail = losses[-max(1, len(losses) // 10) :]
    metrics = {
        "samples": int(n),
        "steps": steps,
        "parameters": int(model.n_parameters()),
        "first_loss": float(losses[0]),
        "final_loss": float(sum(tail) / len(tail)),
        "resumed_from_step": int(resumed_step),
        **extra,
    }
    save_checkpoint(
        out_dir / MODELS_DIR / name,
        model,
        extra={
            "model": name,
            "train_config": config_to_dict(tc),
            "history": cfg.history,
            "future": cfg.future,
            "heldout_objects": list(held_out(upstream)),
            "samples": int(n),
            "final_loss": metrics["final_loss"],
        },
    )
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=["step", "loss", "lr"], lineterminator="\n")
    writer.writeheader()
    for row in loss_curve(losses, tc, cfg.log_every):
        writer.writerow({k: f"{v:.6g}" for k, v in row.items()})
    (out_dir / PLOTS_DIR).mkdir(parents=True, exist_ok=True)
    (out_dir / PLOTS_DIR / f"{name}_loss.csv").write_text(buf.getvalue())
    return metrics
