"""`cspr sweep`'s arguments: seeds, the grid (each key resolved to its place in the config) and
every trial's config, all checked before anything starts (`plan`)."""

from __future__ import annotations

import copy
import itertools
import json
import pathlib
import re
import tempfile

import yaml

from cspr_gym.core.errors import short_repr
from cspr_gym.training.algorithms import LEARNER_KEYS
from cspr_gym.training.config import CSPR_KEYS, ZOO_KEYS, ConfigError, load_config, zoo_names
from cspr_gym.values import read_value


class SweepError(ValueError):
    """A sweep argument or trial that is refused or failed, named."""
    pass


MAX_TRIALS = 1000  # trials of one sweep (seeds x grid points), checked before any is planned
MAX_SEED = 2**32 - 1  # numpy's and SB3's seeds


def parse_seeds(text: str) -> list[int]:
    """'0-4' -> [0, 1, 2, 3, 4]; '0,3,7' and '0-2,5' too. Seeds are whole numbers >= 0, each once."""
    if not isinstance(text, str) or not text.strip():
        raise SweepError(f"--seeds must be a range like 0-4 or a list like 0,3,7; got {text!r}")
    seeds: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise SweepError(f"--seeds {text!r}: {part!r} is not a seed (a whole number >= 0) or a range a-b")
        if len(m.group(1)) > 10 or len(m.group(2) or "") > 10:
            raise SweepError(f"--seeds {short_repr(text)}: {part.strip()[:40]!r} is past the largest seed {MAX_SEED}")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo:
            raise SweepError(f"--seeds {text!r}: the range {part.strip()!r} is empty (its end is below its start)")
        if hi > MAX_SEED:
            raise SweepError(f"--seeds {short_repr(text)}: {hi} is past the largest seed {MAX_SEED}")
        if len(seeds) + hi - lo + 1 > MAX_TRIALS:  # counted before the range is made
            raise SweepError(f"--seeds {short_repr(text)} names {len(seeds) + hi - lo + 1:,} seeds or more; a sweep "
                             f"takes at most {MAX_TRIALS} trials")
        seeds.extend(range(lo, hi + 1))
    if len(set(seeds)) != len(seeds):
        raise SweepError(f"--seeds {text!r} names a seed more than once")
    return seeds


def _split_values(text: str) -> list[str]:
    """Split 'a,[1, 2],b' at the commas outside brackets."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[({":
            depth += 1
        elif ch in "])}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    return [p.strip() for p in parts]


def _env_keywords() -> set[str]:
    from cspr_gym.envs.keywords import settable_keywords

    return settable_keywords()


def resolve_key(key: str, env_id: str) -> tuple[str, ...]:
    """A --grid key as a path into the config file: learner arguments and RL Zoo keys live in the env
    block, `cspr` keys in the cspr block, env keywords in env_kwargs, policy_kwargs.KEY inside
    policy_kwargs. A dotted path (cspr.eval_freq, env_kwargs.w_slack) says it outright."""
    env_kw = _env_keywords()
    parts = tuple(key.split("."))
    if parts[0] == env_id:  # an env id has no dot: "cspr_gym/Ellipse-v0.gamma" names the env block
        parts = parts[1:]
    if any(not p for p in parts) or not parts:
        raise SweepError(f"--grid key {key!r} is not a config key")
    head = parts[0]
    if head == "seed" or parts == ("cspr", "seed"):
        raise SweepError(f"--grid key {key!r}: seeds are given with --seeds")
    if len(parts) == 1:
        if head in (LEARNER_KEYS | ZOO_KEYS) - {"env_kwargs"}:
            return (env_id, head)
        if head in CSPR_KEYS:
            return ("cspr", head)
        if head in env_kw:
            return (env_id, "env_kwargs", head)
    elif len(parts) == 2:
        if head == "cspr" and parts[1] in CSPR_KEYS:
            return ("cspr", parts[1])
        if head == "env_kwargs" and parts[1] in env_kw:
            return (env_id, "env_kwargs", parts[1])
        if head in ("policy_kwargs", "normalize"):
            return (env_id, head, parts[1])
    allowed = sorted((LEARNER_KEYS | ZOO_KEYS | CSPR_KEYS | env_kw) - {"seed", "env_kwargs"})
    raise SweepError(f"--grid key {key!r} is not a config key; allowed: {allowed}, as KEY or with its block "
                     "(cspr.KEY, env_kwargs.KEY, policy_kwargs.KEY, normalize.KEY)")


def parse_grid(items: list[str] | None, env_id: str) -> list[tuple[str, tuple[str, ...], list]]:
    """--grid KEY=V1,V2 ... -> [(KEY, path, [values])]; each value a number, or YAML (true/false,
    null, [lists], words)."""
    grid, seen = [], set()
    for item in items or []:
        if not isinstance(item, str) or "=" not in item:
            raise SweepError(f"--grid expects KEY=V1,V2,...; got {item!r}")
        key, _, text = item.partition("=")
        key = key.strip()
        path = resolve_key(key, env_id)
        if path in seen:
            raise SweepError(f"--grid key {key!r} is given twice")
        seen.add(path)
        raw = _split_values(text)
        if not text.strip() or any(not r for r in raw):
            raise SweepError(f"--grid {item!r}: the grid of {key!r} is empty or has an empty value; give V1,V2,...")
        try:
            values = [read_value(r) for r in raw]
        except ValueError as e:
            raise SweepError(f"--grid {item!r}: cannot read a value: {e}") from None
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise SweepError(f"--grid {item!r} names a value of {key!r} more than once")
        grid.append((key, path, values))
    return grid


def _zoo_string(value) -> str:
    """A dict as RL Zoo's Python-string form, e.g. dict(log_std_init=-1.0, net_arch=dict(pi=[64]))."""
    if isinstance(value, dict):
        return "dict(" + ", ".join(f"{k}={_zoo_string(v)}" for k, v in value.items()) + ")"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_zoo_string(v) for v in value) + "]"
    if isinstance(value, (bool, int, float, str)) or value is None:
        return repr(value)
    for name, cls in zoo_names().items():  # a torch class read from the config goes back by its name
        if value is cls:
            return name
    raise SweepError(f"cannot write {short_repr(value)} into a config string")


def _apply(data: dict, path: tuple[str, ...], value, cfg: dict) -> None:
    """Set the value at path in the raw YAML data (policy_kwargs and normalize are Python strings
    there: the parsed dict is changed and written back in that form)."""
    env_id = path[0]
    if len(path) == 3 and path[1] in ("policy_kwargs", "normalize"):
        current = cfg["zoo"].get(path[1])
        current = dict(current) if isinstance(current, dict) else {}
        current[path[2]] = value
        data[env_id][path[1]] = _zoo_string(current)
        return
    node = data
    for p in path[:-1]:
        if node.get(p) is None:
            node[p] = {}
        node = node[p]
    node[path[-1]] = value


def point_name(index: int, settings: dict) -> str:
    """A grid point's folder: its index and settings, e.g. p0-w_slack=5.0_learning_rate=0.0003."""
    if not settings:
        return "base"
    text = "_".join(f"{k.split('.')[-1]}={json.dumps(v)}" for k, v in settings.items())
    return f"p{index}-" + re.sub(r"[^A-Za-z0-9._=+-]", "", text)[:80]


def plan(config: str, seeds: list[int], grid: list, timesteps: int | None, folder: pathlib.Path) -> list[dict]:
    """Every trial: its grid point, settings, seed, config text and folder; each config checked by
    load_config (the env built once per point) before any trial starts."""
    cfg = load_config(config, check_env=True)
    data = yaml.safe_load(cfg["text"])
    points = []
    keys = [g[0] for g in grid]
    for i, combo in enumerate(itertools.product(*[g[2] for g in grid]) if grid else [()]):
        settings = dict(zip(keys, combo))
        point_data = copy.deepcopy(data)
        for (_, path, _), value in zip(grid, combo):
            _apply(point_data, path, value, cfg)
        points.append((point_name(i, settings), settings, point_data))
    trials = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, settings, point_data in points:
            for seed in seeds:
                trial_data = copy.deepcopy(point_data)
                trial_data.setdefault("cspr", {})
                trial_data["cspr"] = dict(trial_data["cspr"] or {}, seed=seed)
                head = (f"# made by cspr sweep from {config} (grid point {name}: "
                        f"{json.dumps(settings) if settings else 'no grid'}; seed {seed})\n")
                text = head + yaml.safe_dump(trial_data, sort_keys=False)
                trials.append({"point": name, "settings": settings, "seed": seed, "text": text,
                               "config": str(folder / "configs" / f"{name}_s{seed}.yaml"),
                               "dir": str(folder / name / f"seed{seed}"), "timesteps": timesteps})
            check = pathlib.Path(tmp) / "check.yaml"
            check.write_text(trials[-1]["text"])
            try:
                load_config(check, check_env=bool(settings))
            except ConfigError as e:
                where = ", ".join(f"{k}={v!r}" for k, v in settings.items())
                raise SweepError(f"--grid {where}: {str(e).replace(repr(str(check)), 'the trial config')}") from None
    return trials
