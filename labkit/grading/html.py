"""Feedback a student can read: one self-contained HTML page per submission, and the class index.

A student's page shows the exercise, the points, whether the kernel was
sandboxed, the grading seed, a table of checks (points, result, what is
wrong), the written answers under their questions, and the notes. Messages
and questions are Markdown with ``$maths$``, rendered as MathML, which
browsers draw natively: the page needs no JavaScript, fonts or network.
Whatever the student wrote is escaped (raw HTML in an answer is shown as
text, never run).

The instructor's ``index.html`` holds the class's table (click a column
heading to sort by it) and a plot of how many students got each check's full
points: which check did the class miss.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

from labkit.grading.grader import NotebookGrade
from labkit.grading.registry import get_exercise

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 60rem; margin: 2rem auto; padding: 0 1rem;
       color: #1d232a; line-height: 1.45; }
h1 { font-size: 1.5rem; } h2 { font-size: 1.2rem; margin-top: 2rem; }
table { border-collapse: collapse; width: 100%; }
th, td { border-bottom: 1px solid #d0d6dc; padding: .35rem .5rem; text-align: left;
         vertical-align: top; }
th { background: #f1f4f7; }
.pass { color: #1a7f37; font-weight: 600; } .fail, .error { color: #b42318; font-weight: 600; }
.partial { color: #9a6700; font-weight: 600; }
.warn { background: #fff4e5; border: 1px solid #f5b041; padding: .5rem .75rem; }
.answer { background: #f6f8fa; border-left: 3px solid #8c959f; padding: .25rem .75rem; }
.meta { color: #57606a; }
th.sortable { cursor: pointer; } th.sortable::after { content: " \\2195"; color: #8c959f; }
"""


def _markdown():
    from markdown_it import MarkdownIt
    from mdit_py_plugins.dollarmath import dollarmath_plugin

    def math(content: str, display: bool) -> str:
        import latex2mathml.converter

        try:
            return latex2mathml.converter.convert(content, display="block" if display else "inline")
        except Exception:  # maths it cannot parse is shown as written
            return f"<code>{html.escape(content)}</code>"

    md = MarkdownIt("commonmark", {"html": False})
    md.use(
        dollarmath_plugin,
        renderer=lambda content, opts: math(content, bool(opts.get("display_mode"))),
    )
    return md


_MD = None


def render(text: str, inline: bool = False) -> str:
    """Markdown with ``$maths$`` as HTML and MathML; raw HTML in ``text`` is escaped."""
    global _MD
    if _MD is None:
        _MD = _markdown()
    return _MD.renderInline(text) if inline else _MD.render(text)


def _page(title: str, body: str) -> str:
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head>"
        f"<body>{body}</body></html>\n"
    )


def feedback_html(g: NotebookGrade) -> str:
    """One submission's feedback page (self-contained HTML)."""
    name = g.name or g.path.name
    head = f"{g.points:g}/{g.max_points:g} points" if g.results else "not graded"
    ex = g.exercise or "unknown exercise"
    title = get_exercise(g.exercise).title if g.exercise else ""
    parts = [f"<h1>{html.escape(name)}</h1>"]
    parts.append(
        f"<p><strong>{html.escape(ex)}</strong> {html.escape(title)}: "
        f"<strong>{head}</strong> ({html.escape(g.status)})</p>"
    )
    parts.append(
        f"<p class='meta'>Graded in {g.seconds:.1f} s with seed {g.seed} "
        f"({'sandboxed' if g.sandboxed else 'not sandboxed'}).</p>"
    )
    if not g.sandboxed:
        parts.append("<p class='warn'>Not sandboxed: this kernel ran as the grader's user.</p>")
    if g.results:
        rows = "".join(
            f"<tr><td><code>{html.escape(r.name)}</code></td>"
            f"<td>{r.points:g}/{r.max_points:g}</td>"
            f"<td class='{html.escape(r.status)}'>{html.escape(r.status)}</td>"
            f"<td>{render(r.message, inline=True)}</td></tr>"
            for r in g.results
        )
        parts.append(
            "<table><thead><tr><th>check</th><th>points</th><th>result</th>"
            f"<th>what is wrong</th></tr></thead><tbody>{rows}</tbody></table>"
        )
    if g.answers:
        parts.append("<h2>Written answers (marked by hand)</h2>")
        questions = get_exercise(g.exercise).questions if g.exercise else {}
        for qname, text in g.answers.items():
            q = questions.get(qname)
            parts.append(f"<h3>{html.escape(qname)}</h3>")
            if q is not None:
                parts.append(render(q.question))
            answer = render(text) if text else "<p><em>(no answer)</em></p>"
            parts.append(f"<div class='answer'>{answer}</div>")
    if g.notes:
        items = "".join(f"<li>{html.escape(n)}</li>" for n in g.notes)
        parts.append(f"<h2>Notes</h2><ul>{items}</ul>")
    return _page(f"{name}: {head}", "".join(parts))


def _check_plot(grades: list[NotebookGrade]) -> str:
    """An inline PNG: the share of the class with each check's full points."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    names: list[str] = []
    for g in grades:
        names += [r.name for r in g.results if r.name not in names]
    if not names:
        return ""
    full = [
        sum(1 for g in grades for r in g.results if r.name == n and r.points == r.max_points)
        for n in names
    ]
    fig = Figure(figsize=(max(4.0, 0.7 * len(names) + 1.5), 3.0), layout="constrained")
    ax = fig.add_subplot()
    ax.bar(range(len(names)), full, color="#4c72b0")
    ax.set_xticks(range(len(names)), [n.split(".", 1)[-1] for n in names], rotation=30)
    ax.set_ylim(0, max(1, len(grades)))
    ax.set_ylabel("students with full points")
    ax.set_title(f"Each check over the class ({len(grades)} submissions)")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    data = base64.b64encode(buf.getvalue()).decode()
    return f"<img alt='full points per check' src='data:image/png;base64,{data}'>"


_SORT = """
<script>
for (const th of document.querySelectorAll("th.sortable")) {
  th.addEventListener("click", () => {
    const table = th.closest("table"), body = table.tBodies[0];
    const col = [...th.parentNode.children].indexOf(th);
    const up = th.dataset.order !== "up";
    th.dataset.order = up ? "up" : "down";
    const key = (row) => {
      const text = row.children[col].dataset.key ?? row.children[col].textContent;
      const num = parseFloat(text);
      return Number.isNaN(num) ? text.toLowerCase() : num;
    };
    const rows = [...body.rows].sort((a, b) => (key(a) > key(b) ? 1 : key(a) < key(b) ? -1 : 0));
    if (!up) rows.reverse();
    body.append(...rows);
  });
}
</script>
"""


def index_html(grades: list[NotebookGrade], pages: dict[str, str]) -> str:
    """The instructor's page: the class's sortable table and the points per check."""
    checks: list[str] = []
    for g in grades:
        checks += [r.name for r in g.results if r.name not in checks]
    head = "".join(
        f"<th class='sortable'>{html.escape(h)}</th>"
        for h in ["submission", "status", "points", *checks, "seconds"]
    )
    rows = []
    for g in grades:
        name = g.name or g.path.name
        by = {r.name: r for r in g.results}
        cells = [
            f"<td><a href='{html.escape(pages[name])}'>{html.escape(name)}</a></td>",
            f"<td>{html.escape(g.status)}</td>",
            f"<td data-key='{g.points:g}'>{g.points:g}/{g.max_points:g}</td>",
            *[
                f"<td class='{html.escape(by[c].status)}'>{by[c].points:g}</td>"
                if c in by
                else "<td></td>"
                for c in checks
            ],
            f"<td>{g.seconds:.1f}</td>",
        ]
        rows.append("<tr>" + "".join(cells) + "</tr>")
    unsandboxed = sum(not g.sandboxed for g in grades)
    warn = (
        f"<p class='warn'>{unsandboxed} of these kernels ran without the sandbox.</p>"
        if unsandboxed
        else ""
    )
    body = (
        f"<h1>Grades: {len(grades)} submissions</h1>{warn}{_check_plot(grades)}"
        f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>{_SORT}"
    )
    return _page("Grades", body)


def write_html(grades: list[NotebookGrade], folder: str | Path) -> Path:
    """Write each submission's HTML page and ``index.html`` into ``folder``; return the index."""
    from labkit.grading.report import feedback_name

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pages = {}
    for g in grades:
        page = feedback_name(g).removesuffix(".md") + ".html"
        (folder / page).write_text(feedback_html(g), encoding="utf-8")
        pages[g.name or g.path.name] = page
    index = folder / "index.html"
    index.write_text(index_html(grades, pages), encoding="utf-8")
    return index
