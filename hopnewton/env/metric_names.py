"""Every metric's name, in one place: the episode metrics that training logs (:data:`EPISODE_METRICS`) and the scalar
metrics of an evaluation (:data:`SCALAR_METRICS`), with the evaluation metric that stands for each episode metric.

An episode metric is averaged over one episode by the env's kernel (``episode_accumulate_kernel``, one column of
``last_metrics`` each, in this order), logged as ``Metrics/<name>`` (:func:`log_key`) and written as a column of
progress.csv by the runner. An evaluation metric is computed from a recorded rollout over its steady window
(:mod:`hopnewton.eval.metrics`; docs/EVALUATION.md defines each key of metrics.json). Plain Python, no Warp or torch:
the env, the runner, the evaluation and the figures import it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EpisodeMetric:
    """One metric of training's episode statistics."""

    name: str
    """``Metrics/<name>`` in TensorBoard, the ``<name>`` column of progress.csv."""
    unit: str
    meaning: str
    evaluation: str
    """The evaluation metric (a key of :data:`SCALAR_METRICS`) of the same quantity; ``meaning`` says how they
    differ beyond the window (an episode against the steady part of a rollout)."""


EPISODE_METRICS: tuple[EpisodeMetric, ...] = (
    EpisodeMetric("power_w", "W", "mean electrical power of the four motors over the episode", "mean_power_w"),
    EpisodeMetric("vx_error", "m/s", "mean |v_x - v_x_cmd| (evaluation: the RMS error)", "vx_rms_error"),
    EpisodeMetric(
        "apex_error",
        "m",
        "mean |z_apex - z_tgt| over the episode's apexes, z_tgt without any; evaluation's apex (find_apexes)",
        "apex_height_error",
    ),
    EpisodeMetric(
        "contact_fraction",
        "1",
        "fraction of control steps ending with the foot on the ground (evaluation: steps touching it)",
        "stance_fraction",
    ),
    EpisodeMetric("fell", "1", "1 if the episode ended in a failure termination (evaluation: falls per env)", "falls"),
)
METRIC_NAMES: tuple[str, ...] = tuple(m.name for m in EPISODE_METRICS)
NUM_METRICS = len(METRIC_NAMES)


def log_key(name: str) -> str:
    """The TensorBoard tag of episode metric ``name`` (rsl-rl logs the env's ``extras["log"]`` under its keys)."""
    return f"Metrics/{name}"


SCALAR_METRICS: tuple[str, ...] = (
    "mean_power_w",
    "mean_power_flight_w",
    "mean_power_stance_w",
    "stance_fraction",
    "vx_mean",
    "vx_rms_error",
    "z_mean",
    "z_rms_error",
    "apex_height_mean",
    "apex_height_error",
    "apex_height_offset",
    "hop_count",
    "hop_frequency_hz",
    "falls",
    "energy_j",
    "energy_steady_j",
    "distance_m",
    "cost_of_transport",
    "lateral_drift_m",
    "drift_per_5m",
    "heading_change_rad",
)
"""The scalar metrics of an evaluation (each per env and as mean with a 95 % CI in metrics.json), in its order."""
