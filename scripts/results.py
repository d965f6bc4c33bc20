#!/usr/bin/env python3
"""Figures and numbers of the results page (docs/results.md) from the runs of its run set.

    python3 scripts/results.py ROOT [--aurora target/release/aurora] [--out docs/results]

ROOT holds the folders that docs/results.md's run commands write: `thesis/`, `thesis-code/`
(`aurora reproduce --encoders ae`), `thesis-ltc/`, `thesis-code-ltc/` (`--encoders
lstm-thesis-code`), and the sweeps `e100/`, `ltc-special/`, `ltc-e200/`. For each
comparison set and preset this calls `aurora compare` (figures, median and IQR bands) and keeps
its PNGs in OUT/<set>-<preset>/; it runs `aurora analyse latent-fill`, `shuffle`, `density`
and `donut` on every learned run (their answers are cached in ROOT/.results-cache, since a
recurrent latent-fill takes minutes; delete the cache after a change to the analyses); and it writes OUT/numbers.md: for every group of seeds
the median and inter-quartile range of each number the page quotes (the analyses only in the
sets whose claims use them: the 170×170 and 200-epoch attempts are compared on their searches
alone). Quartiles are numpy's
linear ones, as in `aurora compare`. Only runs that reached their last generation count;
the others are listed as incomplete. Runs of one group all have the same number of
generations.

Standard library only.
"""

import argparse
import csv
import glob
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile

PRESETS = ["thesis", "thesis-code"]
FIGURES = ["size", "klc_x", "klc_y", "klc_mean-ma50", "coverage", "rmse-ma50"]
SHUFFLE_SAMPLES = "20"
LATENT_FILL_PER_GENE = "150"
INTRO = f"""Written by `python3 scripts/results.py` from the run set of `docs/results.md`; do
not edit. Each cell is the median [q1, q3] over the group's seeds, at the last generation unless the
column says otherwise. *Size at g*: medians. *Growth, first 1000*: size at generation 999 less size
at 0; *last 1000*: the last generation's less 1000 generations before. *Last 50*: the
mean of the last 50 generations (the `-ma50` curves' final point). *Dead share*: members of
the final archive that are dead throws (spec section 1). *First c < 0*: the first generation
whose `min_curiosity` is negative (runs where none is count as missing). *Latent fill*:
`aurora analyse latent-fill --per-gene {LATENT_FILL_PER_GENE}`, the fraction of the grid's
latent bounding box its codes cover. *Shuffle ratio*: `aurora analyse shuffle --samples
{SHUFFLE_SAMPLES} --seed 0`, the median true-to-shuffled distance over the archive's median
nearest-neighbour distance; *closest shuffled pair*: the smallest true-to-shuffled distance
of a run's sample, over the same spacing. *Shuffled to grid / to archive*: the same test's median
distance from a time-shuffled copy's code to the nearest code of the latent-fill grid / of the
archive, over that spacing; *in box*: the share of shuffled copies inside the grid's bounding box
(claims C18, C19); *reversed / jittered ratio*: the median distance from the recorded code to
the reversed copy's / the locally jittered copy's (neighbouring steps swapped), over that
spacing. *Density ρ*: `aurora analyse density`, Spearman's ρ of each member's mean distance to
its 5 nearest neighbours in the latent and in the ground-truth plane (C3: the thesis reads
inverted density, ρ < 0). *Hole / extent*, *hole / spacing*, *shuffled in hole*: `aurora
analyse donut --samples {SHUFFLE_SAMPLES} --seed 0`, the radius of the largest code-free disc
around the codes' centroid over their extent and over the archive's median nearest-neighbour
spacing, and the share of time-shuffled copies inside it (C16, C17, C35)."""


def quantile(sorted_values, q):
    """Linear interpolation between order statistics (numpy's default, Hyndman-Fan type 7)."""
    if not sorted_values:
        return float("nan")
    h = (len(sorted_values) - 1) * q
    lo = int(h)
    hi = min(lo + 1, len(sorted_values) - 1)
    return sorted_values[lo] + (h - lo) * (sorted_values[hi] - sorted_values[lo])


def summary(values):
    """(median, q1, q3) of the finite values, or None when there are none."""
    v = sorted(x for x in values if x is not None and x == x)
    if not v:
        return None
    return quantile(v, 0.5), quantile(v, 0.25), quantile(v, 0.75)


def fmt(s, digits):
    if s is None:
        return "–"
    m, a, b = s
    return f"{m:.{digits}f} [{a:.{digits}f}, {b:.{digits}f}]"


def is_dead(g0, g1):
    """Spec section 1 (`thesis` genes): θ = g0·π/2, F = 200·g1, dead when F·sin θ ≤ 3·9.81."""
    return 200.0 * g1 * math.sin(g0 * math.pi / 2.0) <= 3.0 * 9.81


def number(text):
    return float(text) if text not in ("", None) else None


class Run:
    """One finished run directory: its metrics, archive and analyses."""

    def __init__(self, path):
        self.path = path
        with open(os.path.join(path, "metrics.csv"), newline="") as f:
            self.rows = list(csv.DictReader(f))
        self.last = self.rows[-1] if self.rows else None
        self.by_generation = {int(r["generation"]): r for r in self.rows}
        with open(os.path.join(path, "config.toml")) as f:
            # `generations` is a top-level key of config.toml, before any table.
            self.generations = int(re.search(r"^generations = (\d+)$", f.read(), re.M).group(1))

    def finished(self):
        return self.generation() == self.generations - 1

    def generation(self):
        return int(self.last["generation"]) if self.last else -1

    def column(self, name):
        return [number(r[name]) for r in self.rows]

    def at(self, name, generation):
        row = self.by_generation.get(generation)
        return number(row[name]) if row else None

    def final(self, name):
        return number(self.last[name])

    def trailing_mean(self, name, window=50):
        """Mean of the last `window` generations' values (the `-ma50` curves' last point)."""
        values = [v for v in self.column(name)[-window:] if v is not None]
        return sum(values) / len(values) if values else None

    def first_negative_curiosity(self):
        for r in self.rows:
            v = number(r.get("min_curiosity"))
            if v is not None and v < 0:
                return int(r["generation"])
        return None

    def dead_share(self):
        with open(os.path.join(self.path, "archive.csv"), newline="") as f:
            members = list(csv.DictReader(f))
        dead = sum(is_dead(float(m["g0"]), float(m["g1"])) for m in members)
        return dead / len(members) if members else None


def analyse(aurora, root, run, kind):
    """The answer of `aurora analyse KIND` on a run (its report, one line or more), cached
    under ROOT/.results-cache."""
    rel = os.path.relpath(run.path, root).replace(os.sep, "__")
    cache = os.path.join(root, ".results-cache", f"{rel}.{kind}.txt")
    if os.path.exists(cache):
        with open(cache) as f:
            return f.read().strip()
    args = [aurora, "analyse", kind, run.path]
    args += ["--samples", SHUFFLE_SAMPLES, "--seed", "0"] if kind in ("shuffle", "donut") else []
    args += ["--per-gene", LATENT_FILL_PER_GENE] if kind == "latent-fill" else []
    print(f"  analyse {kind} {rel}", file=sys.stderr, flush=True)
    out = subprocess.run(args, capture_output=True, text=True, check=True).stdout.strip()
    os.makedirs(os.path.dirname(cache), exist_ok=True)
    with open(cache + ".tmp", "w") as f:
        f.write(out + "\n")
    os.replace(cache + ".tmp", cache)
    return out


def parse_fill(line):
    """`N grid points cover F of the latent bounding box (k of 900 cells)` → F."""
    m = re.search(r"cover ([0-9.]+) of", line)
    return float(m.group(1)) if m else None


def parse_shuffle(line):
    """`… descriptors D = R x the archive's median nearest-neighbour distance N (… the
    closest pair C apart)` → (R, C / N)."""
    m = re.search(r"descriptors [0-9.e+-]+ = ([0-9.e+-]+) x .* distance ([0-9.e+-]+) ", line)
    closest = re.search(r"the closest pair ([0-9.e+-]+) apart", line)
    if not m:
        return None, None
    ratio, spacing = float(m.group(1)), float(m.group(2))
    return ratio, (float(closest.group(1)) / spacing if closest and spacing > 0 else None)


def parse_copies(text, copy):
    """The line of `analyse shuffle`'s report on one kind of copy (`shuffled`, `reversed`,
    `jittered`): `  shuffled: median distance, in spacings, to the recorded descriptor R, to
    the nearest archive member A, to the nearest of the N latent-fill grid codes G; K of M
    inside the grid's box` → (R, A, G, K / M), None where the report lacks a value."""
    line = re.search(rf"^\s*{copy}: (.*)$", text, re.M)
    if not line:
        return None, None, None, None
    line = line.group(1)

    def value(pattern):
        m = re.search(pattern, line)
        return float(m.group(1)) if m else None

    inside = re.search(r"(\d+) of (\d+) inside the grid's box", line)
    return (
        value(r"to the recorded descriptor ([0-9.e+-]+)"),
        value(r"to the nearest archive member ([0-9.e+-]+)"),
        value(r"latent-fill grid codes ([0-9.e+-]+)"),
        int(inside.group(1)) / int(inside.group(2)) if inside and int(inside.group(2)) else None,
    )


def parse_density(text):
    """`density correspondence: Spearman rho R between …` → R."""
    m = re.search(r"Spearman rho ([0-9.e+-]+)", text)
    return float(m.group(1)) if m else None


def parse_donut(text):
    """`empty centre: no code within R of the codes' centroid (…), F of their extent E and S x
    the archive's median nearest-neighbour spacing N; K of M time-shuffled copies land inside
    it` → (F, S, K / M)."""
    m = re.search(
        r"([0-9.e+-]+) of their extent [0-9.e+-]+ and ([0-9.e+-]+) x the archive's .*; "
        r"(\d+) of (\d+) time-shuffled copies land inside it",
        text,
    )
    if not m:
        return None, None, None
    k, n = int(m.group(3)), int(m.group(4))
    return float(m.group(1)), float(m.group(2)), k / n if n else None


def group_key(name):
    """A run directory's name without its seed: the runs of one group differ only there."""
    return re.sub(r"_?seed=\d+", "", name)


def collect(patterns):
    """Finished runs matching the glob patterns, grouped by name without the seed, and the
    unfinished ones."""
    groups, unfinished = {}, []
    for pattern in patterns:
        for path in sorted(glob.glob(pattern)):
            if not os.path.exists(os.path.join(path, "metrics.csv")):
                continue
            run = Run(path)
            if not run.finished():
                unfinished.append(f"{path} (at generation {run.generation()})")
                continue
            key = os.path.basename(os.path.dirname(os.path.dirname(path)))
            key += "/" + group_key(os.path.basename(path))
            groups.setdefault(key, []).append(run)
    return groups, unfinished


COLUMNS = [
    "group", "seeds", "final size", "final size, min–max", "size at g0 / g50 / g350",
    "growth, first 1000", "growth, last 1000", "KLC mean", "KLC x", "KLC y",
    "KLC mean, last 50", "coverage", "RMSE", "RMSE, last 50", "dead share", "first c < 0",
    "latent fill", "shuffle ratio", "closest shuffled pair", "shuffled to grid",
    "shuffled to archive", "shuffled in box", "reversed ratio", "jittered ratio", "density ρ",
    "hole / extent", "hole / spacing", "shuffled in hole",
]
# The columns of the encoder analyses, from "latent fill" on: "–" for runs without an encoder
# and in the sets whose claims do not use them.
ANALYSED = len(COLUMNS) - COLUMNS.index("latent fill")


def learned(run):
    """Whether a run's variant has an encoder (the analyses need one)."""
    return not re.search(r"variant=(handcoded|genotype)", os.path.basename(run.path))


def table(groups, aurora, root, analyses):
    """The markdown table of the groups, one row each, the columns of COLUMNS; the analyses'
    columns only where `analyses` is set."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for key, runs in groups.items():
        last = runs[0].generation()

        def size(g):
            return [r.at("size", g) for r in runs]

        def growth(a, b):
            return [y - x for x, y in zip(size(a), size(b)) if x is not None and y is not None]

        def of(values, digits):
            return fmt(summary(values), digits)

        analysed = ["–"] * ANALYSED
        if analyses and learned(runs[0]):
            texts = [analyse(aurora, root, r, "shuffle") for r in runs]
            shuffles = [parse_shuffle(t) for t in texts]
            shuffled = [parse_copies(t, "shuffled") for t in texts]
            donuts = [parse_donut(analyse(aurora, root, r, "donut")) for r in runs]

            def column(rows, i, digits):
                return of([row[i] for row in rows], digits)

            analysed = [
                of([parse_fill(analyse(aurora, root, r, "latent-fill")) for r in runs], 3),
                column(shuffles, 0, 1),
                column(shuffles, 1, 2),
                column(shuffled, 2, 1),
                column(shuffled, 1, 1),
                column(shuffled, 3, 2),
                of([parse_copies(t, "reversed")[0] for t in texts], 1),
                of([parse_copies(t, "jittered")[0] for t in texts], 2),
                of([parse_density(analyse(aurora, root, r, "density")) for r in runs], 3),
                column(donuts, 0, 3),
                column(donuts, 1, 1),
                column(donuts, 2, 2),
            ]
        cells = [
            key,
            str(len(runs)),
            of(size(last), 0),
            f"{min(size(last)):.0f}–{max(size(last)):.0f}",
            " / ".join(of(size(g), 0).split(" ")[0] for g in (0, 50, 350)),
            of(growth(0, 999), 0),
            of(growth(last - 1000, last), 0),
            of([r.final("klc_mean") for r in runs], 3),
            of([r.final("klc_x") for r in runs], 3),
            of([r.final("klc_y") for r in runs], 3),
            of([r.trailing_mean("klc_mean") for r in runs], 3),
            of([r.final("coverage") for r in runs], 3),
            of([r.final("rmse") for r in runs], 4),
            of([r.trailing_mean("rmse") for r in runs], 4),
            of([r.dead_share() for r in runs], 3),
            of([r.first_negative_curiosity() for r in runs], 0),
            *analysed,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def pairs(groups, a, b):
    """How many seeds have final size of group `a` above that of group `b`, seed by seed."""
    seed = lambda r: int(re.search(r"seed=(\d+)", r.path).group(1))  # noqa: E731
    sa = {seed(r): r.final("size") for r in groups.get(a, [])}
    sb = {seed(r): r.final("size") for r in groups.get(b, [])}
    common = sorted(set(sa) & set(sb))
    return sum(sa[s] > sb[s] for s in common), len(common)


def compare(aurora, dirs, out):
    """`aurora compare` over the run directories, keeping the chosen figures' PNGs in `out`."""
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([aurora, "compare", *dirs, "--out", tmp], check=True, capture_output=True)
        os.makedirs(out, exist_ok=True)
        for name in FIGURES:
            if not os.path.exists(os.path.join(tmp, f"{name}.png")):
                continue  # rmse figures exist only where a run learns
            shutil.copyfile(os.path.join(tmp, f"{name}.png"), os.path.join(out, f"{name}.png"))
        shutil.copyfile(os.path.join(tmp, "summary.csv"), os.path.join(out, "summary.csv"))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", help="the folder the run set was written into")
    parser.add_argument("--aurora", default="target/release/aurora", help="the aurora binary")
    parser.add_argument("--out", default="docs/results", help="where the figures and numbers go")
    args = parser.parse_args()
    root, aurora = args.root, os.path.abspath(args.aurora)
    if not os.path.isdir(root):
        sys.exit(f"error: {root} is not a folder; give the folder the run set was written into")
    if not os.access(aurora, os.X_OK):
        sys.exit(f"error: {aurora} is not an executable; run cargo build --release or pass --aurora")

    doc = ["# Numbers of the results page", "", INTRO, ""]
    sets = {
        "ae500": lambda p: [f"{root}/{p}/runs/*"],
        "e100": lambda p: [
            f"{root}/{p}/runs/variant=*",
            f"{root}/e100/runs/*_preset={p}_*",
            f"{root}/{p}-ltc/runs/encoder=*",
        ],
        "ltc": lambda p: [
            f"{root}/{p}-ltc/runs/encoder=*_variant=pretrained_*",
            f"{root}/ltc-special/runs/preset={p}_*",
            f"{root}/ltc-e200/runs/preset={p}_*",
        ],
    }
    titles = {
        "ae500": "Section 4.1 set: handcoded, genotype, AURORA-AE at E = 500",
        "e100": "Section 4.2 set: AURORA-AE at E = 100 beside the thesis-code LSTM",
        "ltc": "The pretrained thesis-code LSTM: default, 170×170 grid, 200 epochs",
    }
    all_groups = {}
    for name, patterns in sets.items():
        for preset in PRESETS:
            print(f"{name}-{preset}", file=sys.stderr, flush=True)
            groups, unfinished = collect(patterns(preset))
            if not groups:
                doc += [f"## {titles[name]} (`{preset}`)", "", "No finished runs.", ""]
                continue
            dirs = [r.path for runs in groups.values() for r in runs]
            compare(aurora, dirs, f"{args.out}/{name}-{preset}")
            doc += [f"## {titles[name]} (`{preset}`)", ""]
            doc += [f"Figures: `{name}-{preset}/`.", ""]
            doc += table(groups, aurora, root, analyses=name != "ltc")
            if unfinished:
                left_out = "; ".join(os.path.relpath(u, root) for u in unfinished)
                doc += ["", "Incomplete, left out: " + left_out]
            doc.append("")
            all_groups.update({f"{preset}:{k}": v for k, v in groups.items()})

    doc += ["## Pretrained against incremental, seed by seed (final size)", ""]
    doc += ["| pretrained group | incremental group | seeds where pretrained is larger |"]
    doc += ["|---|---|---|"]
    for k in sorted(all_groups):
        if "variant=pretrained" in k and "encoder=" in k and "pretrain_grid" not in k:
            other = k.replace("variant=pretrained", "variant=incremental")
            if other in all_groups:
                wins, n = pairs(all_groups, k, other)
                doc.append(f"| {k} | {other} | {wins} of {n} |")
    doc.append("")
    os.makedirs(args.out, exist_ok=True)
    with open(f"{args.out}/numbers.md.tmp", "w") as f:
        f.write("\n".join(doc))
    os.replace(f"{args.out}/numbers.md.tmp", f"{args.out}/numbers.md")
    print(f"wrote {args.out}/numbers.md", file=sys.stderr)


if __name__ == "__main__":
    main()
