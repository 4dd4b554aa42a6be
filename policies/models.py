"""Model factory: a validated `expertad.ModelConfig` from a (Hydra) config plus observation shapes.

The observation sizes of the config (history, bev_channels, ..., num_actions) are always taken
from the observation shapes (the env's observation_spec or a dataset), so the same model config
file works for any observation layout; everything else (sizes, ablation switches) comes from the
config. `kind` selects Expert-ADS ("expert") or DenseADS ("dense").
"""

from __future__ import annotations

from typing import Any, Mapping

from omegaconf import DictConfig, OmegaConf
from torch import nn

from expertad.config import ModelConfig
from expertad.model import DenseADS, ExpertADS
from expertad.contract import DEFAULT_OBS_SHAPES, key_name

__all__ = ["model_config", "build_model", "obs_shapes_of_config", "config_obs_fields"]


def _plain(cfg: Mapping[str, Any] | None) -> dict[str, Any]:
    if cfg is None:
        return {}
    if isinstance(cfg, DictConfig):  # omegaconf DictConfig -> plain dict (interpolations resolved)
        return dict(OmegaConf.to_container(cfg, resolve=True))
    if hasattr(cfg, "to_dict"):
        return dict(cfg.to_dict())
    return dict(cfg)


def config_obs_fields(obs_shapes: Mapping) -> dict[str, int]:
    """ModelConfig observation fields implied by per-sample observation shapes."""
    s = {key_name(k): tuple(v) for k, v in obs_shapes.items()}

    def need(name: str, ndim: int) -> tuple:
        if name not in s:
            raise ValueError(f"observation lacks {name!r} (the model reads it)")
        if len(s[name]) != ndim:
            raise ValueError(f"observation {name!r} has shape {s[name]}, expected {ndim} dims "
                             f"like {DEFAULT_OBS_SHAPES[tuple(name.split('.')) if '.' in name else name]}")
        return s[name]

    t, c, h, w = need("bev", 4)
    k, t_agents, f_agents = need("agents", 3)
    m, p, f_lane = need("map", 3)
    t_ego, f_ego = need("ego", 2)
    (n_cmd,) = need("nav.command", 1)
    r, f_ref = need("nav.ref_points", 2)
    (n_act,) = need("action_mask", 1)
    if not t == t_agents == t_ego:
        raise ValueError(f"history lengths disagree: bev T={t}, agents T={t_agents}, ego T={t_ego}")
    return dict(history=t, bev_channels=c, bev_height=h, bev_width=w, num_agents=k, agent_features=f_agents,
                num_lanes=m, lane_points=p, lane_features=f_lane, ego_features=f_ego, num_commands=n_cmd,
                num_ref_points=r, ref_point_features=f_ref, num_actions=n_act)


def obs_shapes_of_config(cfg) -> dict:
    """Per-sample observation shapes a ModelConfig expects (keys as in policies.OBS_KEYS)."""
    return cfg.obs_shapes()


def model_config(cfg: Mapping[str, Any] | None = None, obs_shapes: Mapping | None = None,
                 default_obs_shapes: Mapping | None = None):
    """A validated expertad.ModelConfig (ValueError naming the field on bad values). The observation
    sizes: from `obs_shapes` (they win over `cfg`), else those `cfg` sets, else from
    `default_obs_shapes` (a dataset's), else docs/CONTRACTS.md's."""
    values = _plain(cfg)
    values.setdefault("kind", "expert")
    if default_obs_shapes is not None:
        values = {**config_obs_fields(default_obs_shapes), **values}
    if obs_shapes is not None:
        values.update(config_obs_fields(obs_shapes))
    return ModelConfig.from_dict(values)


def build_model(cfg: Mapping[str, Any] | None = None, obs_shapes: Mapping | None = None) -> nn.Module:
    """ExpertADS or DenseADS from a config (None -> default Expert-ADS) and observation shapes."""
    config = model_config(cfg, obs_shapes)
    cls = ExpertADS if config.kind == "expert" else DenseADS
    return cls(config)
