"""How far to trust a fit, as the Fit tab shows it: a coloured badge with the verdict (ok,
doubtful, failed) and its reason in words, from the fit's quality
(:class:`handviz.fitting.quality.FitQuality`, measured on the whole frame)."""

from __future__ import annotations

import html
from typing import Any

#: the badge's colour per verdict (background)
VERDICT_COLOURS = {"ok": "#2f9e44", "doubtful": "#e8a317", "failed": "#d9381e"}
UNMEASURED_COLOUR = "#868e96"


def verdict_text(result: Any) -> tuple[str, str]:
    """(verdict, reason) of a fit result: its quality's, or "not measured" without one."""
    quality = getattr(result, "quality", None)
    if quality is None:
        return "not measured", "this fit comes without a quality measure"
    return quality.verdict, quality.reason


def verdict_badge(result: Any, frame_index: int) -> str:
    """The badge (HTML): the verdict in a coloured box, then the reason in words."""
    verdict, why = verdict_text(result)
    colour = VERDICT_COLOURS.get(verdict, UNMEASURED_COLOUR)
    return (
        '<div style="margin:0 0.5em;font-size:0.9em;line-height:1.5">'
        f'<span class="handviz-verdict" data-verdict="{html.escape(verdict)}" '
        f'style="background:{colour};color:white;font-weight:700;padding:1px 8px;'
        f'border-radius:4px;text-transform:uppercase">{html.escape(verdict)}</span> '
        f"fit of frame {frame_index}: {html.escape(why)}</div>"
    )
