"""The env's keywords, read from CsprTrackingEnv's docstring (their one description), and the
keyword table of docs/environment.md made from them: `python -m cspr_gym.envs.keywords` prints
the table, `--write docs/environment.md` puts it between that page's keyword-table markers."""

from __future__ import annotations

import argparse
import pathlib
import re
import sys

BEGIN = "<!-- keyword table: made by python -m cspr_gym.envs.keywords from CsprTrackingEnv's docstring -->"
END = "<!-- end of keyword table -->"
_ENTRY = re.compile(r"^(?P<names>\w+(?:, \w+)*) \[(?P<defaults>[^\]]*)\]: (?P<meaning>.*)$", re.S)


def keyword_entries(doc: str | None = None) -> list[tuple[list[str], list[str], str]]:
    """(names, defaults as written, meaning) per entry of the docstring's keyword list."""
    if doc is None:
        from cspr_gym.envs.tracking import CsprTrackingEnv

        doc = CsprTrackingEnv.__doc__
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


def markdown_table(doc: str | None = None) -> str:
    """The README's keyword table: one row per docstring entry."""
    rows = ["| keyword | default | meaning |", "|---|---|---|"]
    for names, defaults, meaning in keyword_entries(doc):
        shown = defaults if len(set(defaults)) > 1 else defaults[:1]
        rows.append(f"| {', '.join(f'`{n}`' for n in names)} | {', '.join(_cell(d) for d in shown)} | {meaning} |")
    return "\n".join(rows)


def readme_block(readme: str) -> str:
    """The table between the README's markers."""
    if BEGIN not in readme or END not in readme:
        raise ValueError(f"the README has no keyword-table markers ({BEGIN!r} ... {END!r})")
    return readme.split(BEGIN, 1)[1].split(END, 1)[0].strip("\n")


def main(argv=None) -> int:
    """Print the table, or write it into a README between its markers."""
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
