"""``summary.md``'s certificate section: a line per design, and each explanation once (issue 23: it was said 10 times).

A gain file's ``certificate.covers`` is one paragraph: what is (or is not) proven for that design, then why that
matters, in words every design without a certificate shares ("Each of the 66 vertex closed loops is stable on its
own ... often too strict for a wide uncertainty set"). The summary keeps each design's own first sentence on its
line (with its numbers: rho, the largest vertex spectral radius) and gives each distinct remainder once, naming the
designs it is said of. No text is altered, only grouped: what is said of a design is what its gain file says.
"""

from __future__ import annotations

from collections.abc import Sequence

from tuner.design.tuned import Design

__all__ = ["certificate_lines"]


def _split(covers: str) -> tuple[str, str]:
    """(the first sentence, the rest) of a ``covers`` paragraph."""
    head, _, tail = covers.partition(". ")
    return head, tail.strip()


def certificate_lines(designs: Sequence[Design]) -> list[str]:
    """The section's list: ``- `pitch-pid`, `roll-pid`: no certificate: <first sentence>.``, then each remainder shared
    by several designs once (``Of `pitch-pid`, `pitch-lqr`: <rest>``); a remainder said of one design stays on its line."""
    said: list[tuple[str, str, str]] = []  # (design, first sentence, rest)
    for d in designs:
        c = d.certificate
        head, tail = _split(str(c.get("covers", "")))
        if c.get("holds"):
            head = f"stability proven over the hull, rho = {c['rho']:.5f} per sample, decay {c['decay_rate']:.3g} 1/s: {head}"
        else:
            head = f"no certificate: {head}"
        said.append((f"`{d.axis}-{d.controller}`", head, tail))
    shared: dict[str, list[str]] = {}
    for who, _, tail in said:
        if tail:
            shared.setdefault(tail, []).append(who)
    shared = {tail: names for tail, names in shared.items() if len(names) > 1}
    heads: dict[str, list[str]] = {}
    for who, head, tail in said:
        text = head.rstrip(".") + (f". {tail}" if tail and tail not in shared else "")
        heads.setdefault(text, []).append(who)
    lines = [f"- {', '.join(names)}: {text.rstrip('.')}." for text, names in heads.items()]
    if shared:
        lines.append("")
    for text, names in shared.items():
        lines += [f"Of {', '.join(names)}: {text.rstrip('.')}.", ""]
    return lines
