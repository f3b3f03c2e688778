"""The env's keywords as data: name, default, what is allowed, meaning and the check, once.

From `KEYWORDS` are made the env's check of each keyword (`check_keywords`, before anything is
built), the keyword list of CsprTrackingEnv's docstring (`keyword_docstring`) and the keyword
table of docs/environment.md (`python -m cspr_gym.envs.keywords` prints it, `--write
docs/environment.md` puts it between that page's keyword-table markers); tests/test_docs.py
checks the names and defaults against the env's signature. The error sources' switches come
from `cspr_gym.plant.config.ERROR_SOURCES`. Checks that relate keywords to one another (a base
controller's gains, a headless display) stay in the env.
"""

from __future__ import annotations

import argparse
import pathlib
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass

from cspr_gym.core.distributions import TRAJECTORY_SEED_SETS
from cspr_gym.core.errors import check_bool, check_choice, check_int, check_range, short_repr
from cspr_gym.core.trajectories import FAMILIES, MAX_PERIODS
from cspr_gym.plant.config import ERROR_SOURCES, randomization_ranges

BEGIN = "<!-- keyword table: made by python -m cspr_gym.envs.keywords from cspr_gym/envs/keywords.py -->"
END = "<!-- end of keyword table -->"
_ENTRY = re.compile(r"^(?P<names>\w+(?:, \w+)*) \[(?P<defaults>[^\]]*)\]: (?P<meaning>.*)$", re.S)

MAX_RENDER_SIZE = 8192  # pixels of a rendered frame's side
MAX_ACTION_DELAY = 50  # policy steps of control latency (1 s at 50 Hz)
MAX_PREVIEW_STEPS = 250  # policy steps of reference preview (5 s at 50 Hz: two periods of the combined motion)
MAX_PREVIEW_POINTS = 16  # preview points (12 observation entries each)
# [low, high) of the plant seeds each set draws from; disjoint, so training never meets a
# validation plant (model selection) and neither meets a test plant (reported results).
PLANT_SEED_SETS = {"train": (0, 1_000_000), "validation": (1_000_000, 1_001_000), "test": (2_000_000, 2_001_000)}


@dataclass(frozen=True)
class Keyword:
    """One entry of the keyword list: names that share a meaning, their defaults (as written in
    the docs), what values are allowed, the meaning, and one check per name (check(name, value),
    raising a ValueError that names it; None where the value is checked where it is used)."""

    names: tuple[str, ...]
    defaults: tuple[str, ...]
    allowed: str
    meaning: str
    checks: tuple[Callable | None, ...]
    group: str = ""  # a family of keywords a reader asks for by name ("noise": noise_keywords())

    def __post_init__(self):
        for what in ("defaults", "checks"):
            if len(getattr(self, what)) not in (1, len(self.names)):
                raise ValueError(f"keyword entry {self.names}: {len(getattr(self, what))} {what} for "
                                 f"{len(self.names)} names")


def _number(low=None, high=None, low_open=False):
    return lambda k, v: check_range(k, v, low=low, high=high, low_open=low_open)


def _whole(low, high=None):
    return lambda k, v: check_int(k, v, low=low, high=high)


def _choice(options):
    return lambda k, v: check_choice(k, v, list(options))


def _dict_or_none(what: str):
    def check(k, v):
        if v is not None and not isinstance(v, dict):
            raise ValueError(f"{k} must be a dict of {what} or None; got {short_repr(v)}")
    return check


def _seeds(sets: dict):
    def check(k, v):
        if isinstance(v, str):
            check_choice(k, v, list(sets))
            return
        if not isinstance(v, (list, tuple)) or not v:
            raise ValueError(f"{k} must be one of {list(sets)} or a non-empty list of seeds; got {short_repr(v)}")
        for s in v:
            check_int(f"{k} entry", s, low=0)
    return check


def _preview(k, v):
    if v is None:
        return
    if not isinstance(v, (list, tuple)) or not v:
        raise ValueError(f"{k} must be None or a non-empty list of policy-step offsets, e.g. [5, 10, 25]; got "
                         f"{short_repr(v)}")
    if len(v) > MAX_PREVIEW_POINTS:
        raise ValueError(f"{k} has {len(v)} offsets; at most {MAX_PREVIEW_POINTS} are allowed")
    for h in v:
        check_int(f"{k} entry", h, low=1, high=MAX_PREVIEW_STEPS)
    if any(b <= a for a, b in zip(v, v[1:])):
        raise ValueError(f"{k} must be strictly increasing; got {short_repr(v)}")


def _camera_name(k, v):
    if not isinstance(v, str):
        raise ValueError(f"{k} must be a camera name; got {short_repr(v)}")


def _render_mode(k, v):
    if v not in (None, "human", "rgb_array"):
        raise ValueError(f"{k} must be None, 'human' or 'rgb_array'; got {short_repr(v)}")


def _floor(k, v):
    from cspr_gym.plant.plant import command_floor  # the drive loop's own check (imports MuJoCo)

    command_floor(k, v)


_SOURCES = tuple(src.name for src in ERROR_SOURCES)
NONNEG, POSITIVE = "a number >= 0", "a number > 0"

KEYWORDS: tuple[Keyword, ...] = (
    Keyword(("trajectory", "trajectory_params"), ("family of the id", "None"),
            f"one of {', '.join(FAMILIES)}; a dict or None",
            "trajectory and its design/robot parameters, as `cspr trajectory --set`",
            (_choice(sorted(FAMILIES)), _dict_or_none("design/robot parameters"))),
    Keyword(("trajectory_distribution", "trajectory_seeds"), ("None", '"train"'),
            "`{parameter: [low, high]}` or None; a seed set or a list of seeds",
            "ranges `{\"mu1\": [0.6, 1.2], ...}` of the family's design parameters: each reset draws a trajectory "
            "that the feasibility checks accept (redrawn otherwise; info's `trajectory_redraws`) from a trajectory "
            "seed of `trajectory_seeds` (sets as `plant_seeds`; `reset(options={\"trajectory_seed\": s})`), and the "
            "observation gains the drawn parameters (docs/trajectories.md)",
            (_dict_or_none("parameter ranges"), _seeds(TRAJECTORY_SEED_SETS))),
    Keyword(("trajectory_nominal",), ("False",), "True or False",
            "with a trajectory_distribution, every episode on the family's own trajectory (its defaults: the paper's "
            "example) instead of a draw, observed on the distribution's scale: a generalist scored against the "
            "specialist", (check_bool,)),
    Keyword(("observe_last_period",), ("False",), "True or False",
            "memory for the policy: the observation repeats the position, orientation and cable-length errors and "
            "the action of one period earlier (the nearest whole step; zeros in the first period), what a "
            "repetitive controller learns from", (check_bool,)),
    Keyword(("preview_steps",), ("None",), f"None or a strictly increasing list of whole numbers in [1, "
            f"{MAX_PREVIEW_STEPS}] (at most {MAX_PREVIEW_POINTS})",
            "reference preview, as a real controller streams it: for each offset h (policy steps) the observation "
            "gains the reference position [mm] and rotation [deg] h steps ahead relative to this step's reference, "
            "and the feedforward tensions [N] there (the last step's beyond the episode's end)", (_preview,)),
    Keyword(("fidelity",), ('"realistic"',), '`"ideal"` or `"realistic"`',
            '`"ideal"` (the paper\'s plant, fixed) or `"realistic"`', (_choice(("ideal", "realistic")),)),
    Keyword(_SOURCES, ("True",), "True or False",
            "the realistic plant's error sources (`cspr_gym.plant.config.ERROR_SOURCES`)", (check_bool,)),
    Keyword(("randomize",), ("True",), "True or False",
            "draw every plant parameter per episode from its range (`cspr_gym.plant.config.RANDOMIZATION_RANGES`)",
            (check_bool,)),
    Keyword(("randomization",), ("None",), "`{parameter: [low, high] or {\"scale\": s}}` or None",
            "per-parameter ranges in place of `RANDOMIZATION_RANGES`: `{\"EA\": [250, 350]}` moves a range, "
            "`{\"winding_scale\": {\"scale\": 2}}` multiplies both its ends (docs/plant.md); `None`: the training "
            "ranges, bit for bit", (lambda k, v: randomization_ranges(v),)),
    Keyword(("plant_seeds",), ('"train"',), "a seed set or a non-empty list of seeds >= 0",
            '`"train"` [0, 1e6), `"validation"` [1e6, 1e6+1000), `"test"` [2e6, 2e6+1000), or a list; '
            '`reset(options={"plant_seed": s})` picks one', (_seeds(PLANT_SEED_SETS),)),
    Keyword(("control_rate_hz",), ("50",), POSITIVE, "policy rate (env `dt` = 0.02 s)", (_number(0.0, low_open=True),)),
    Keyword(("drive_rate_hz",), ("500",), f"{POSITIVE}, a whole multiple of `control_rate_hz`",
            "the drives' PD rate (a whole multiple of `control_rate_hz` and a whole fraction of the physics rate "
            "1 / `physics_dt`)", (_number(0.0, low_open=True),)),
    Keyword(("physics_dt",), ("0.0005",), "in [1e-05, 0.01]",
            "MuJoCo's timestep [s], from 1e-5 (so a step ends) to 0.01 (the study in models/cspr/README.md)",
            (_number(1e-5, 0.01),)),
    Keyword(("transition_periods", "periods"), ("4", "3"), f"whole numbers in [0, {MAX_PERIODS}], [1, {MAX_PERIODS}]",
            "episode = blend from rest + periods (860 steps)", (_whole(0, MAX_PERIODS), _whole(1, MAX_PERIODS))),
    Keyword(("action_scale_mm",), ("10",), POSITIVE,
            "cable-length correction per unit action, ramped linearly from the previous one over the env step",
            (_number(0.0, low_open=True),)),
    Keyword(("residual_scale",), ("1",), "a number in (0, 1]",
            "the policy's own bound, a fraction of `action_scale_mm`: the action moves the correction by at most "
            "this x `action_scale_mm` from the base controller's, while the base keeps the whole bound (a residual "
            "on a strong base can be small; its exploration shrinks with it)", (_number(0.0, 1.0, low_open=True),)),
    Keyword(("residual_tension_floor_N",), ("None",), "None or a number >= 0",
            "slack guard: the correction may not take a drive command below min(this, the baseline drive's "
            "command); info's `residual_limited_time_s` says how long it cut the correction", (_floor,)),
    Keyword(("kp", "kd"), ("150", "12"), NONNEG, "the drives' PD gains [N/m, N s/m]", (_number(0.0),)),
    Keyword(("w_position", "w_orientation", "w_action_rate", "w_slack"), ("1", "0.5", "0.05", "1"), NONNEG,
            "reward weights", (_number(0.0),)),
    Keyword(("position_scale_mm", "orientation_scale_deg"), ("5", "1"), POSITIVE, "widths of the tracking terms",
            (_number(0.0, low_open=True),)),
    Keyword(("w_tension_margin", "tension_margin_N"), ("0", "0.1"), f"{NONNEG}; {POSITIVE}",
            "dense slack penalty: its weight, and the tension below which it starts (the step's mean of "
            "max(0, 1 - lowest tension / margin))", (_number(0.0), _number(0.0, low_open=True))),
    Keyword(("position_noise_mm", "orientation_noise_deg", "velocity_noise", "length_noise_mm"),
            ("0.1", "0.05", "0.005", "0.01"), NONNEG,
            "observation noise (std; `velocity_noise` in m/s and rad/s), from the env's np_random", (_number(0.0),),
            group="noise"),
    Keyword(("divergence_mm", "max_slack_s"), ("250", "0.5"), POSITIVE,
            "termination thresholds (position error; time a cable stays slack)", (_number(0.0, low_open=True),)),
    Keyword(("action_delay_steps",), ("0",), f"a whole number in [0, {MAX_ACTION_DELAY}]",
            "control latency: the drives get the correction chosen this many policy steps earlier (none before "
            "the first)", (_whole(0, MAX_ACTION_DELAY),)),
    Keyword(("closed_form",), ("False",), "True or False", "the paper's closed-form feedforward on the periodic phase",
            (check_bool,)),
    Keyword(("allow_infeasible",), ("False",), "True or False",
            "accept trajectories that fail a feasibility condition", (check_bool,)),
    Keyword(("render_mode", "width", "height", "camera"), ("None", "640", "480", '"oblique"'),
            f"None, `\"rgb_array\"` or `\"human\"`; whole numbers in [1, {MAX_RENDER_SIZE}]; a camera of the model",
            "`\"rgb_array\"` (headless with `MUJOCO_GL=egl`) or `\"human\"`; `camera` one of the model's (`front`, "
            "`oblique`, `top`)", (_render_mode, _whole(1, MAX_RENDER_SIZE), _whole(1, MAX_RENDER_SIZE), _camera_name)),
    Keyword(("base_controller", "base_controller_kwargs"), ('"feedforward"', "None"),
            "`\"feedforward\"` or a controller of `CONTROLLERS`; a dict of its gains or None",
            "what the action is added to: the analytic baseline alone, or a controller that needs no reinforcement "
            "learning (`\"task_pi\"`, `\"repetitive\"`, `\"ilc\"`: the PI plus a table learned across trials, the "
            "shipped one for this env's setting or `{\"table\": FILE}`; docs/ilc.md) with its gains (default: the "
            "tuned ones); the drives get the sum, clipped to [-1, 1] x `action_scale_mm`, and the observation gains "
            "the base's correction; see docs/controllers.md",
            (None, _dict_or_none("gains"))),
)


def _per_name(kw: Keyword, what: str) -> tuple:
    values = getattr(kw, what)
    return values * len(kw.names) if len(values) == 1 else values


# keywords a config, --set or a sweep may not set: the seed set is the command's (train, validation
# or test plants), the render mode the rendering command's
NOT_SETTABLE = ("plant_seeds", "render_mode")


def names() -> list[str]:
    """Every keyword of the env, in the list's order."""
    return [n for kw in KEYWORDS for n in kw.names]


def settable_keywords() -> set[str]:
    """The keywords a config's env_kwargs, `--set` or a sweep's grid may give."""
    return set(names()) - set(NOT_SETTABLE)


def check_settable(values: dict, where: str = "--set") -> None:
    """Refuse keywords a command may not set (unknown ones, the seed set, the render mode), by name."""
    if not isinstance(values, dict):
        raise ValueError(f"{where} must be a mapping of env keywords; got {short_repr(values)}")
    unknown = sorted(map(str, set(values) - settable_keywords()))
    if unknown:
        raise ValueError(f"{where}: env keyword(s) {short_repr(unknown)} cannot be set here; allowed: "
                         f"{sorted(settable_keywords())}")


def defaults() -> dict:
    """{keyword: default value}, read from the defaults as written in the list (the trajectory's,
    "family of the id", is None: the env id's own)."""
    import ast

    out = {}
    for kw in KEYWORDS:
        for name, text in zip(kw.names, _per_name(kw, "defaults")):
            out[name] = None if text == "family of the id" else ast.literal_eval(text)
    return out


def noise_keywords() -> tuple[str, ...]:
    """The observation-noise keywords (the entry of group "noise")."""
    return next(kw.names for kw in KEYWORDS if kw.group == "noise")


def check_keywords(values: dict) -> None:
    """Refuse a bad keyword by name: each value by its entry's check, in the list's order."""
    for kw in KEYWORDS:
        for name, check in zip(kw.names, _per_name(kw, "checks")):
            if check is not None:
                check(name, values[name])


def keyword_docstring(indent: int = 6, width: int = 100) -> str:
    """The docstring's keyword list: `names [defaults]: meaning`, wrapped (the form keyword_entries reads)."""
    import textwrap

    lines = []
    for kw in KEYWORDS:
        text = f"{', '.join(kw.names)} [{', '.join(kw.defaults)}]: {kw.meaning}"
        lines += textwrap.wrap(text, width=width, initial_indent=" " * indent, subsequent_indent=" " * (indent + 2),
                               break_on_hyphens=False)
    return "\n".join(lines) + "\n"


def keyword_entries(doc: str | None = None) -> list[tuple[list[str], list[str], str]]:
    """(names, defaults as written, meaning) per entry: of KEYWORDS, or as read back from a
    docstring's keyword list (indented six spaces, continuation lines eight)."""
    if doc is None:
        return [(list(kw.names), list(_per_name(kw, "defaults")), kw.meaning) for kw in KEYWORDS]
    entries, current = [], None
    for line in doc.splitlines():
        if line.startswith("      ") and not line.startswith("        "):
            current = [line.strip()]
            entries.append(current)
        elif line.startswith("        ") and current is not None:
            current.append(line.strip())
        else:
            current = None
    out = []
    for lines in entries:
        text = " ".join(lines)
        m = _ENTRY.match(text)
        if m is None:
            raise ValueError(f"keyword entry not of the form 'names [defaults]: meaning': {text!r}")
        names = m["names"].split(", ")
        defaults = [d.strip() for d in m["defaults"].split(",")]
        if len(defaults) == 1:
            defaults *= len(names)
        if len(defaults) != len(names):
            raise ValueError(f"keyword entry {m['names']!r} has {len(defaults)} defaults for {len(names)} names")
        out.append((names, defaults, m["meaning"]))
    return out


def _cell(default: str) -> str:
    return f"`{default}`" if default in ("None", "True", "False") or default.startswith('"') else default


def markdown_table() -> str:
    """docs/environment.md's keyword table: one row per entry of KEYWORDS."""
    rows = ["| keyword | default | allowed | meaning |", "|---|---|---|---|"]
    for kw in KEYWORDS:
        defaults = _per_name(kw, "defaults")
        shown = defaults if len(set(defaults)) > 1 else defaults[:1]
        rows.append(f"| {', '.join(f'`{n}`' for n in kw.names)} | {', '.join(_cell(d) for d in shown)} | "
                    f"{kw.allowed} | {kw.meaning} |")
    return "\n".join(rows)


def readme_block(readme: str) -> str:
    """The table between the page's markers."""
    if BEGIN not in readme or END not in readme:
        raise ValueError(f"the README has no keyword-table markers ({BEGIN!r} ... {END!r})")
    return readme.split(BEGIN, 1)[1].split(END, 1)[0].strip("\n")


def main(argv=None) -> int:
    """Print the table, or write it into a page between its markers."""
    ap = argparse.ArgumentParser(prog="python -m cspr_gym.envs.keywords", description=__doc__)
    ap.add_argument("--write", metavar="README.md", help="replace the table between the markers of this file")
    args = ap.parse_args(argv)
    table = markdown_table()
    if not args.write:
        print(table)
        return 0
    from cspr_gym.core.atomic import atomic_write

    path = pathlib.Path(args.write)
    text = path.read_text()
    readme_block(text)  # refuses a file without the markers
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    atomic_write(str(path), lambda f: f.write(f"{head}{BEGIN}\n{table}\n{END}{tail}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
