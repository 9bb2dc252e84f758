"""The leaderboard's plot: the metric of every submission in arrival order, and the best so
far, as a plain SVG (no plotting library: a browser draws it, and so does any viewer)."""

from __future__ import annotations

from html import escape

from .leaderboard import Leaderboard
from .protocol import Direction

WIDTH, HEIGHT = 720, 340
LEFT, RIGHT, TOP, BOTTOM = 70, 20, 30, 50
TICKS = 5


def _scale(low: float, high: float) -> tuple[float, float]:
    """The value range shown: a margin around the values, not below 0 for values that
    cannot be negative (rates, errors, counts)."""
    pad = (high - low) * 0.08 if high - low > 1e-12 else (abs(high) * 0.1 or 1.0)
    return (max(low - pad, 0.0) if low >= 0 else low - pad), high + pad


def metric_plot_svg(board: Leaderboard) -> str:
    points = board.submissions
    values = [p.value for p in points]
    low, high = _scale(min(values, default=0.0), max(values, default=1.0))
    plot_w, plot_h = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM
    n = max(len(points), 1)

    def x(i: int) -> float:
        return LEFT + (plot_w * (i + 0.5) / n)

    def y(v: float) -> float:
        return TOP + plot_h * (1 - (v - low) / (high - low))

    better = "higher" if board.direction is Direction.HIGHER_IS_BETTER else "lower"
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" '
             f'viewBox="0 0 {WIDTH} {HEIGHT}" role="img" aria-label="{escape(board.metric)} '
             f'per submission" font-family="sans-serif" font-size="12">',
             f'<rect x="{LEFT}" y="{TOP}" width="{plot_w}" height="{plot_h}" fill="#fafafa" '
             'stroke="#999"/>',
             f'<text x="{LEFT}" y="18" font-weight="bold">{escape(board.task)}: '
             f'{escape(board.metric)} per submission ({better} is better)</text>']
    for k in range(TICKS + 1):
        v = low + (high - low) * k / TICKS
        parts.append(f'<line x1="{LEFT - 4}" x2="{LEFT + plot_w}" y1="{y(v):.1f}" '
                     f'y2="{y(v):.1f}" stroke="#e0e0e0"/>')
        parts.append(f'<text x="{LEFT - 8}" y="{y(v) + 4:.1f}" text-anchor="end">{v:.4g}'
                     '</text>')
    best: list[tuple[float, float]] = []
    for i, point in enumerate(points):
        so_far = best[-1][1] if best else point.value
        pick = max if board.direction is Direction.HIGHER_IS_BETTER else min
        best.append((x(i), pick(so_far, point.value)))
        parts.append(f'<text x="{x(i):.1f}" y="{TOP + plot_h + 16}" text-anchor="middle">'
                     f'{i + 1}</text>')
    if best:
        path = " ".join(f"{px:.1f},{y(v):.1f}" for px, v in best)
        parts.append(f'<polyline points="{path}" fill="none" stroke="#2a7" '
                     'stroke-width="2" stroke-dasharray="5 3"/>')
    for i, point in enumerate(points):
        colour = "#c33" if point.failed else "#25c"
        parts.append(f'<circle class="submission" cx="{x(i):.1f}" cy="{y(point.value):.1f}" '
                     f'r="5" fill="{colour}"><title>{escape(point.submitter)} on '
                     f'{escape(point.dataset)}: {point.value:.6g}</title></circle>')
    parts.append(f'<text x="{LEFT + plot_w / 2}" y="{HEIGHT - 10}" text-anchor="middle">'
                 'submission (dashed: best so far; red: some cases failed)</text>')
    parts.append("</svg>")
    return "\n".join(parts)
