"""PPO schedules: pure functions of the frame counter, so a resumed run follows the same curve."""

from __future__ import annotations

__all__ = ["actor_lr_scale", "anneal_scale", "decaying_coeff_at"]


def actor_lr_scale(frames: int, warmup_frames: int, ramp_frames: int) -> float:
    """0 during the critic warm-up, then a linear ramp to 1 over `ramp_frames` (PIRLNav)."""
    if frames < warmup_frames:
        return 0.0
    if ramp_frames <= 0:
        return 1.0
    return min(1.0, (frames - warmup_frames + 1) / ramp_frames)


def anneal_scale(frames: int, total_frames: int, enabled: bool) -> float:
    return max(0.0, 1.0 - frames / total_frames) if enabled else 1.0


def decaying_coeff_at(frames: int, coeff: float, warmup_frames: int, decay_frames: int) -> float:
    """Full weight through the warm-up, then a linear decay to 0 over `decay_frames` (0: constant).

    The schedule of both anchors of the policy: the KL to the BC policy (`loss.kl_bc_*`) and the
    cross-entropy to the teacher's labels (`loss.teacher_*`)."""
    if decay_frames <= 0 or frames < warmup_frames:
        return float(coeff)
    return float(coeff) * max(0.0, 1.0 - (frames - warmup_frames) / decay_frames)
