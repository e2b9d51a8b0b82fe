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
    """The section's list: ``- `pitch-pid`, `roll-pid`: no certificate; <first sentence>.``, then each shared remainder
    once (``Of `pitch-pid`, `pitch-lqr`: <rest>``)."""
    heads: dict[str, list[str]] = {}
    tails: dict[str, list[str]] = {}
    for d in designs:
        c = d.certificate
        head, tail = _split(str(c.get("covers", "")))
        if c.get("holds"):
            head = f"stability proven over the hull, rho = {c['rho']:.5f} per sample, decay {c['decay_rate']:.3g} 1/s: {head}"
        else:
            head = f"no certificate: {head}"
        who = f"`{d.axis}-{d.controller}`"
        heads.setdefault(head, []).append(who)
        if tail:
            tails.setdefault(tail, []).append(who)
    lines = [f"- {', '.join(names)}: {text.rstrip('.')}." for text, names in heads.items()]
    if tails:
        lines.append("")
    for text, names in tails.items():
        lines += [f"Of {', '.join(names)}: {text.rstrip('.')}.", ""]
    return lines
