"""The leaderboard's web page: plain HTML (a table and the SVG plot), no scripts."""

from __future__ import annotations

import time
from html import escape
from urllib.parse import quote

from .leaderboard import Leaderboard
from .plot import metric_plot_svg

STYLE = """body{font-family:sans-serif;margin:2em;color:#222}
table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #ccc;padding:4px 10px}
th{background:#eee}td.num{text-align:right;font-variant-numeric:tabular-nums}
nav a{margin-right:1em}.chosen{font-weight:bold}"""


def _when(stamp: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M", time.gmtime(stamp))


def leaderboard_html(board: Leaderboard) -> str:
    task = escape(board.task)
    links = " ".join(
        f'<a class="{"chosen" if m.name == board.metric else ""}" '
        f'href="?metric={quote(m.name)}">{escape(m.name)}</a>' for m in board.metrics)
    header = "".join(f"<th>{escape(m.name)}</th>" for m in board.metrics)
    rows = []
    for e in board.entries:
        cells = "".join(f'<td class="num">{e.metrics[m.name]:.6g}</td>' if m.name in e.metrics
                        else "<td></td>" for m in board.metrics)
        rows.append(f'<tr class="entry" data-id="{escape(e.id)}"><td class="num">{e.rank}</td>'
                    f'<td class="submitter">{escape(e.submitter)}</td>'
                    f"<td>{escape(e.dataset)}</td>{cells}"
                    f'<td class="num">{e.cases}</td><td class="num">{e.failed}</td>'
                    f"<td>{_when(e.submitted_at)}</td></tr>")
    body = "\n".join(rows) or (f'<tr><td colspan="{6 + len(board.metrics)}">no results yet'
                               "</td></tr>")
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Brass leaderboard: {task}</title>
<style>{STYLE}</style></head><body>
<h1>Leaderboard: {task}</h1>
<nav>rank by: {links} · <a href="/v1/leaderboards/{quote(board.task)}">JSON</a></nav>
<table id="leaderboard"><thead><tr><th>rank</th><th>submitter</th><th>dataset</th>{header}
<th>cases</th><th>failed</th><th>submitted (UTC)</th></tr></thead>
<tbody>
{body}
</tbody></table>
<figure>{metric_plot_svg(board)}</figure>
</body></html>
"""
