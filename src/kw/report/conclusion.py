"""What a run shows, in three to five findings, each with its one number: the first thing ``reports/index.html``
shows and the README's conclusion (``kw docs-numbers`` writes it there from the same metrics, and
``tests/test_docs_numbers.py`` fails when the README's differs).

Inputs are the flat metrics of ``metrics/eval.json`` (``<row>/[<suite>/]<metric>``, ``<suite>/episodes``) and the
claims of ``metrics/claims.json`` (``[<suite>/]<a>-<b>/<metric>/{difference,low,high}``). Counts are read as
``round(accuracy x episodes)``. A finding whose metrics the run lacks is left out; the wording of a finding follows
its numbers (a claim whose interval holds 0 says so), never the other way round.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from typing import List, Mapping, Optional

from kw.data.prepared_split import is_heldin


@dataclass(frozen=True)
class Finding:
    """``lead``: the finding in a few words (bold on the page); ``detail``: its number and what it is measured on."""

    lead: str
    detail: str


def _count(metrics: Mapping[str, float], row: str, suite: str = "", metric: str = "object_accuracy") -> Optional[tuple]:
    """``(successes, episodes)`` of ``row`` on ``suite`` (``""``: the held-out suites together), or None when the
    run lacks either."""
    prefix = f"{suite}/" if suite else ""
    share, total = metrics.get(f"{row}/{prefix}{metric}"), metrics.get(f"{prefix}episodes")
    if share is None or not total:
        return None
    return round(share * total), int(total)


def _level(count: tuple, ceiling: tuple, leads: tuple) -> str:
    """``leads[0]`` at 90% or more of the ceiling's successes, ``leads[1]`` at half or more, else ``leads[2]``; none
    but the last when nothing succeeded."""
    if count[0] and count[0] >= 0.9 * ceiling[0]:
        return leads[0]
    return leads[1] if count[0] and count[0] >= 0.5 * ceiling[0] else leads[2]


def _interval(claims: Mapping[str, float], name: str, digits: int, unit: str) -> Optional[tuple]:
    """``(word, "+1.69 dB [1.31, 2.03]")`` of a claim: above, below, or no different (the interval holds 0)."""
    try:
        d, lo, hi = (claims[f"{name}/{p}"] for p in ("difference", "low", "high"))
    except KeyError:
        return None
    word = "no different from" if lo <= 0 <= hi else ("above" if d > 0 else "below")
    return word, f"{d:+.{digits}f}{unit} [{lo:.{digits}f}, {hi:.{digits}f}]"


def conclusion(metrics: Mapping[str, float], claims: Mapping[str, float]) -> List[Finding]:
    """The run's findings, in reading order (see the module docstring)."""
    suites = sorted({k.split("/")[0] for k in metrics if k.endswith("/episodes")})
    seen = next((s for s in suites if is_heldin(s)), None)
    out: List[Finding] = []
    oracle = _count(metrics, "oracle", seen) if seen else None
    if oracle:
        works = (
            "The interpolation half works." if oracle[0] >= 0.8 * oracle[1] else "The interpolation half falls short."
        )
        out.append(
            Finding(
                works,
                f"From the true key frames, the learned gaps and FILM move the right cube in "
                f"{oracle[0]} of {oracle[1]} seen-task episodes (the oracle row).",
            )
        )
    generated, ceiling = (_count(metrics, row, seen) if seen else None for row in ("keyworld", "vae"))
    if generated and ceiling:
        lead = _level(
            generated,
            ceiling,
            (
                "The generator reads the scene.",
                "The generator reads the scene in part.",
                "The generator does not read the scene yet.",
            ),
        )
        out.append(
            Finding(
                lead,
                f"It moves the right cube in {generated[0]} of {generated[1]} seen-task episodes "
                f"(training goals in new arrangements), where the true key frames through its VAE "
                f"reach {ceiling[0]}.",
            )
        )
    held, held_ceiling = _count(metrics, "keyworld"), _count(metrics, "vae")
    if held and held_ceiling:
        lead = _level(
            held,
            held_ceiling,
            ("Held out it generalises.", "Held out it generalises in part.", "Held out it does not generalise."),
        )
        out.append(
            Finding(
                lead,
                f"It moves the right cube in {held[0]} of {held[1]} episodes of new goals, objects, "
                f"slots and chained steps; the VAE ceiling: {held_ceiling[0]}.",
            )
        )
    psnr = _interval(claims, f"{seen}/keyworld-static/psnr", 2, " dB") if seen else None
    if psnr:
        verb = {"above": "beats", "below": "trails", "no different from": "matches"}[psnr[0]]
        out.append(
            Finding(
                f"Its PSNR {verb} copying the first frame.",
                f"On seen tasks, against the static row: {psnr[1]} (paired bootstrap, 95%).",
            )
        )
    lookup = _count(metrics, "retrieval", seen) if seen else None
    if lookup:
        out.append(
            Finding(
                "Memory earns little.",
                f"The nearest training episode, played from the given frame, "
                f"moves the right cube in {lookup[0]} of {lookup[1]} seen-task "
                "episodes.",
            )
        )
    return out[:5]


def as_html(findings: List[Finding]) -> str:
    """The findings as an HTML list (escaped), the lead of each in bold."""
    import html

    items = "".join(
        f"<li>{f'<strong>{html.escape(f.lead)}</strong> ' if f.lead else ''}{html.escape(f.detail)}</li>"
        for f in findings
    )
    return f'<ul class="conclusion">{items}</ul>'


def as_markdown(findings: List[Finding], width: int = 118) -> str:
    """The findings as a Markdown list, each item wrapped at ``width`` columns."""
    items = [
        textwrap.fill(
            f"- **{f.lead}** {f.detail}",
            width=width,
            subsequent_indent="  ",
            break_long_words=False,
            break_on_hyphens=False,
        )
        for f in findings
    ]
    return "\n".join(items) + "\n"
