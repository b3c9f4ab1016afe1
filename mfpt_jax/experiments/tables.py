"""Summary tables: plain text, Markdown, LaTeX (booktabs) and CSV.

Each row of a summary (`metrics.summarize`) becomes one line: the group fields,
seeds, the fraction converged, and median [95 % interval] of iterations, trials and
compute seconds. CSV holds every field of the summary, unformatted.
"""

from __future__ import annotations

import csv
import io

FORMATS = ("text", "markdown", "latex", "csv")

COLUMNS = (
    ("iterations", "iterations_to_optimal", "{:,.0f}"),
    ("trials", "trials", "{:,.0f}"),
    ("compute [s]", "compute_time_s", "{:.3g}"),
)


def _cells(summary, by):
    head = [*by, "seeds", "converged", *(c[0] for c in COLUMNS)]
    body = []
    for s in summary:
        row = [str(s.get(b)) for b in by] + [str(s["n"]), f"{s['converged']:.0%}"]
        for _, m, fmt in COLUMNS:
            v = s.get(m)
            if v is None or v != v:
                row.append("-")
            else:
                lo, hi = fmt.format(s[m + "_lo"]), fmt.format(s[m + "_hi"])
                row.append(f"{fmt.format(v)} [{lo}, {hi}]")
        body.append(row)
    return head, body


def text(summary, by=("algorithm",)) -> str:
    """Aligned plain-text table of medians [95 % interval] per group."""
    head, body = _cells(summary, by)
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    line = lambda r: "  ".join(x.ljust(w) for x, w in zip(r, widths, strict=True))  # noqa: E731
    return "\n".join([line(head), line(["-" * w for w in widths]), *map(line, body)])


def markdown(summary, by=("algorithm",)) -> str:
    head, body = _cells(summary, by)
    rule = ["---"] * len(by) + ["---:"] * (len(head) - len(by))
    rows = [head, rule, *body]
    return "\n".join(
        "| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows
    )


_TEX = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}


def _tex(s: str) -> str:
    return "".join(_TEX.get(ch, ch) for ch in s)


def latex(summary, by=("algorithm",)) -> str:
    """A booktabs `tabular` (needs \\usepackage{booktabs})."""
    head, body = _cells(summary, by)
    spec = "l" * len(by) + "r" * (len(head) - len(by))
    lines = [f"\\begin{{tabular}}{{{spec}}}", r"\toprule"]
    lines.append(" & ".join(map(_tex, head)) + r" \\")
    lines.append(r"\midrule")
    lines += [" & ".join(map(_tex, r)) + r" \\" for r in body]
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines)


def csv_text(summary, by=None) -> str:
    """Every field of every summary row (the `by` argument is not needed)."""
    keys = list(dict.fromkeys(k for s in summary for k in s))
    buf = io.StringIO()
    w = csv.DictWriter(buf, keys, lineterminator="\n")
    w.writeheader()
    w.writerows(summary)
    return buf.getvalue()


def render(summary, fmt: str = "text", by=("algorithm",)) -> str:
    """The summary as one of `FORMATS`."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {list(FORMATS)}, got {fmt!r}")
    return {"text": text, "markdown": markdown, "latex": latex, "csv": csv_text}[fmt](
        summary, by
    )
