"""The one template of the three sweep bodies of :mod:`.sweep`, and the generator that writes them to
``kernels/_sweep_bodies.py``.

The bodies (:func:`._sweep_bodies._sweep_step`: whole members on 2D views, any tau;
:func:`._sweep_bodies._sweep_step_flat`: whole members without delay, every per-site array in one
flat view of the packed buffer; :func:`._sweep_bodies._band_step`: a band of rows of one member,
its edge rows deferred to a side buffer) run the same RK4 stage structure (stage 1 on row i, 2 on
i - 1, 3 on i - 2, 4 and the finish on i - 3) with small variations: where a site's values are
read (``at``), the periodic wrap slot or the band's extra rows, the delayed and the recomputing
stage functions, and the stage-4 block written once, or twice for a band's deferred and in-place
rows. The template writes each variation once, as Jinja2 conditionals and macros over one text.

Why generated source, and why straight-line code
------------------------------------------------
The template expands into the statements the kernels run, not into calls of shared helpers: the
stage blocks moved into shared inline helpers measured 0.74-0.75x (batch 16, L = 64, interleaved
A/B; BENCHMARKS.md), so every body is written out in full. The output is a committed module, not
source made at import: Numba's on-disk cache (``cache=True``) keys compiled code on a real source
file. ``tests/test_sweep.py`` renders the template and asserts that the result is exactly the
committed ``_sweep_bodies.py``, so that file is never edited by hand: edit this one and run

    python -m myometrium.kernels._sweep_template

The rendered bodies take the step's stage parameters (``p0``, ``ph``, ``p1``: the packed record at
t, t + h/2, t + h, which differ in D(t) only) and read a noise field filled before them
(``sweep._member_chunk``, ``sweep.advance_rows``); every site evaluates the expressions of the
four-pass oracle (:mod:`.lattice`) in its order, so the sweep gives its bits (tests/test_sweep.py).
``python -m myometrium.kernels._sweep_template --compare OLD.py`` checks the bodies of the module
file ``OLD.py`` (``git show REV:src/myometrium/kernels/sweep.py > OLD.py``) against the template's:
run it before committing a change to the template that is meant to change no compiled code.

Each site's gain is alpha s_i, s_i its gain sensitivity (slot ``S_GAIN``, ``gs``): where it hands
alpha to a stage function the template first writes ``g = (alpha * s_i if _GAIN else alpha)`` as a
statement of its own (inside a call's argument list the branch would keep the arrays already
pushed for the call alive across it, with reference counting in the site loops). ``_GAIN`` is a
module global, 0 here and 1 in the copies :func:`.sweep.kernels_for` compiles for runs with
sensitivities or release times; Numba freezes a global into the machine code, so the default
kernels neither load the slot nor multiply (the product in every site and stage measured 0.90x
[0.85, 0.96], batch 4, L = 64, one thread, interleaved A/B; BENCHMARKS.md), and the copies give
the default kernels' bits at s_i = 1 (alpha * 1.0 is alpha).

Lines the template writes whole are wrapped at the project's line length by :func:`wrap`, at the
commas between a call's (or a signature's) arguments, which changes no statement.

Jinja2 (the ``test`` extra) is needed only to generate and to run that test; nothing imports this
module at run time. The template lives beside the module it generates, in the package, so that both
move together and the test can import it.
"""

from __future__ import annotations

import sys
import types
from pathlib import Path

#: Where the generated bodies go.
TARGET = Path(__file__).with_name("_sweep_bodies.py")
#: The bodies, in the order of the generated module.
NAMES = ("_sweep_step", "_sweep_step_flat", "_band_step")
#: Line length of the generated source (pyproject.toml, [tool.ruff]).
LINE = 100

#: The slot offsets of the flat view (:func:`._sweep_bodies._sweep_step_flat`) of each per-site
#: array the 2D bodies index as ``a[y, x]``.
FLAT = {"V": "oV", "g": "oG", "Vp": "oP", "mu": "oM", "npb": "oN", "cb": "oC", "vref": "oR",
        "s1": "o1", "s2": "o2", "smu2": "o3", "gs": "oS"}

#: Per body: its signature's arguments and its docstring.
SIGNATURES = {
    "step": ("_sweep_step", ("V, g, Vp, mu, npb, cb, gs, vref, s1, s2, smu2, hist, R0, R1, R2, R3, LOC, "
                             "RD, XI, k, a0, ah, a1, p0, ph, p1, tau_steps, acc_on")),
    "flat": ("_sweep_step_flat", "Pf, V, R0, R1, R2, R3, LOC, k, a0, ah, a1, p0, ph, p1, acc_on, SS"),
    "band": ("_band_step", ("V, g, Vp, mu, Dv, Dg, Dp, Dm, npb, cb, gs, vref, s1, s2, smu2, hist, R0, R1, "
                            "R2, R3, LOC, RD, XI, y0, y1, k, a0, ah, a1, p0, ph, p1, tau_steps, acc_on")),
}

DOCS = {
    "step": '''One RK4 step (stages, noise, guard, delay history, window sums) of one member by one sweep.

    ``p0``, ``ph``, ``p1`` are the packed parameters at the step's stage times t, t + h/2, t + h
    (they differ only in D(t); the step's noise amplitude is ``p0[P_SIGMA]``); the noise field XI
    is filled beforehand (``sweep._member_chunk``).

    Every array argument is a distinct allocation or a disjoint part of one (``noalias`` is valid).
    Rings are (5, w) with slots 0..3 by (unwrapped row) & 3 and slot ``_WRAP`` for row 0's values,
    kept for row L - 1. R0 holds copies of the old V rows, R1..R3 the stage V outputs; their rows
    carry periodic halo columns (logical x at column x + 1), so every row is one branch-free loop
    over x in [0, L). Returns the first bad flat site in row order or -1.''',
    "flat": ''':func:`_sweep_step` for tau = 0: the same sweep, the same values, bit for bit. ``Pf`` is the
    member's packed buffer as one flat array (slots ``SS`` doubles apart), ``V`` its V slot as an
    (L, L) view (for the row copies into ring R0 and the guard search).

    The recomputing stage functions (``_c1`` .. ``_c4``) with every per-site array of the member
    (state, coefficients, window sums, noise field) addressed in one flat view of its packed buffer
    at slot offsets that are compile-time constants in the kernels_for copies (slot length
    L*L + PAD): one base register and one index for all eleven arrays instead of a pointer each
    (which LLVM recomputed and spilled for every row loop). 1.10x [1.05, 1.16] against the same
    stage functions on 2D views (batch 16, L = 64, interleaved A/B; BENCHMARKS.md). Only in those
    copies (``sweep._member_chunk`` routes to it when ``_FIXED_L`` is set): with run-time offsets
    LLVM cannot tell the eleven arrays apart and the loops lose their vectorisation (L = 32 and 128
    ran at half their rate); the generic kernels run :func:`_sweep_step`.''',
    "band": '''Rows [y0, y1) of one RK4 step, in place: the sweep of :func:`_sweep_step` on a band of rows.
    A band computes the stage values of the three rows on either side that its own rows need (stage
    1 on rows y0-3 .. y1+2, stage 2 on y0-2 .. y1+1, stage 3 on y0-1 .. y1, stage 4 on its rows)
    from the old state, periodic in y, and needs no wrap slot. What the other bands read of a band
    (the old V of its first and last four rows, the old g, Vp, mu of its first and last three) must
    stay old until every band is done, so the new state of its first and last EDGE rows
    (``_deferred``) goes to the side buffer (Dv, Dg, Dp, Dm) and is copied in after the bands
    (``sweep._write_deferred``); every other row is written in place. The noise field XI is filled
    beforehand. Returns the first bad flat site of the band in row order or -1.

    In place because a second state buffer costs memory traffic: with old and new state in two
    buffers the bands run 0.84-0.89x this one at L = 512 and ~0.95x at L = 256, but 1.05x at
    L = 64, where the deferred rows' copy costs ~3 us a step (BENCHMARKS.md).''',
}

HEADER = '''\
# GENERATED FILE, DO NOT EDIT: written by myometrium/kernels/_sweep_template.py from its template
# (python -m myometrium.kernels._sweep_template); tests/test_sweep.py checks that it is up to date.
"""The three sweep bodies of :mod:`.sweep`, generated from one template
(:mod:`._sweep_template`): :func:`_sweep_step` (whole members, 2D views, any tau),
:func:`_sweep_step_flat` (whole members, tau = 0, one flat view of the packed buffer) and
:func:`_band_step` (a band of rows of one member). Each is written out as straight-line code; the
per-site functions they inline are in :mod:`._sweep_sites`.
"""

import math

from numba import njit, uint64

from ..model.equations import P_DT, P_SIGMA, P_VMAX, P_VT
from ._sweep_sites import (
    _FIXED_L, _GAIN, _LOCROW, _WRAP, _c1, _c2, _c3, _deferred, _deferred_slot, _delayed_row, _f4,
    _halo, _s1, _s2, _s4,
)
from .lattice import _FAST
from .layout import (
    PAD, S_C, S_G, S_GAIN, S_MU, S_NOISE, S_NP, S_S1, S_S2, S_SMU2, S_V, S_VP, S_VREF,
)

__all__ = ["_band_step", "_sweep_step", "_sweep_step_flat"]
'''

# The body template. Variables: v ("step", "flat" or "band"; step, flat, band the same as booleans),
# name, args, doc; at(a) is the site (y, x) of per-site array a: a[y, x] on 2D views, Pf[o + q] in
# the flat view. Macros return text at indentation 0, placed with the indent filter.
TEMPLATE = r'''
{% macro stage_loops(n) %}
{% set src = ["R0", "R1", "R2"][n - 1] %}
{% set dst = ["R1", "R2", "R3"][n - 1] %}
{% set cargs = {1: "x, R0, om, o, oq, " ~ at("g") ~ ", " ~ at("Vp") ~ ", " ~ at("mu") ~ ", " ~ at("npb") ~ ", " ~ at("cb") ~ ", R1, LOC, bo, g0, half, p0, VT",
                2: "x, R1, om, o, oq, " ~ at("V") ~ ", " ~ at("g") ~ ", " ~ at("Vp") ~ ", " ~ at("mu") ~ ", " ~ at("npb") ~ ", " ~ at("cb") ~ ", R2, LOC, bo, g0, gh, half, ph, VT",
                3: "x, R1, R2, om, o, oq, " ~ at("V") ~ ", " ~ at("g") ~ ", " ~ at("Vp") ~ ", " ~ at("mu") ~ ", " ~ at("npb") ~ ", " ~ at("cb") ~ ", R3, LOC, bo, g0, gh, half, h, ph, VT"}[n] %}
{% if flat %}
qy = uint64(y * L)
for x in range(L):
    q = qy + uint64(x)
    g0 = {{ ga("a0") }}
{% if n > 1 %}
    gh = {{ ga("ah") }}
{% endif %}
    _c{{ n }}({{ cargs }})
{% else %}
if delayed:
    _delayed_row(RD, hist, k, tau_steps, {{ ["0.0", "0.5", "0.5"][n - 1] }}, y, L)
    for x in range(L):
{% if n == 1 %}
        g0 = {{ ga("a0") }}
        _s1(x, R0, om, o, oq, g, Vp, mu, npb, cb, y, RD, delayed, R1, LOC, bo, g0, half, p0, VT)
{% else %}
        gh = {{ ga("ah") }}
        _s2(x, {{ src }}, om, o, oq, V, g, Vp, mu, npb, cb, y, RD, delayed, {{ dst }}, LOC, bo, gh, {{ "half" if n == 2 else "h" }}, ph, VT)
{% endif %}
else:
    for x in range(L):
        g0 = {{ ga("a0") }}
{% if n > 1 %}
        gh = {{ ga("ah") }}
{% endif %}
        _c{{ n }}({{ cargs }})
{% endif %}
_halo({{ dst }}, o, L)
{% if not band %}
if r == 0:
    for x in range(L + 2):
        {{ dst }}[_WRAP, x] = {{ dst }}[0, x]
{% endif %}
{%- endmacro %}
{% macro rows(n) %}
y = r % L
o = r & 3
om = (r - 1) & 3
{% if band %}
oq = (r + 1) & 3
bo = uint64(o) * _LOCROW
{% else %}
bo = uint64(o) * _LOCROW
oq = _WRAP if r == L - 1 else (r + 1) & 3
{% endif %}
{{ stage_loops(n)|trim }}
{%- endmacro %}
{% macro stage4(acc, out, row) %}
{% if flat %}
for x in range(L):
{% if acc %}
    q = qy + uint64(x)
    g1 = {{ ga("a1") }}
    vn, mn = _f4(x, R3, om, o, oq, Pf, q, oV, oG, oP, oM, oN, oC, oX, LOC, bo, g1, h6, p1, VT, sq)
{% else %}
    g1 = {{ ga("a1", "Pf[oS + qy + uint64(x)]") }}
    vn, mn = _f4(x, R3, om, o, oq, Pf, qy + uint64(x), oV, oG, oP, oM, oN, oC, oX, LOC, bo, g1, h6, p1, VT, sq)
{% endif %}
{% else %}
for x in range(L):
    g1 = {{ ga("a1") }}
    vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, {{ out }}, npb, cb, y, RD, delayed, LOC, bo, g1, h6, p1, VT, XI, sq, {{ row }})
{% endif %}
    nb += 0 if abs(vn) < vmax else 1
{% if acc %}
    dv = vn - {{ at("vref") }}
    {{ at("s1") }} += dv
    {{ at("s2") }} += dv * dv
    {{ at("smu2") }} += mn * mn
{% endif %}
{%- endmacro %}
{% macro finish(out, vout, row) %}
# stage 4 fused with the finish of lattice._finish_rows: the guard counts bad
# sites (an integer sum vectorises; the first bad site is searched only if
# there is one) and, in the analysis window, the window sums are updated
# while V and mu are in registers
if acc_on:
{{ stage4(True, out, row)|trim|indent(4, true) }}
else:
{{ stage4(False, out, row)|trim|indent(4, true) }}
if nb > 0 and bad < 0:
    for x in range(L):
        if not (abs({{ vout }}[{{ row }}, x]) < vmax):
            bad = y * L + x
            break
{% if not flat %}
if delayed:
    for x in range(n_row):  # a loop, not 64 scalar copies (see n_row)
        hist[hslot, y * L + x] = {{ vout }}[{{ row }}, x]
{% endif %}
{%- endmacro %}
@njit(**_FAST)
def {{ name }}({{ args }}):
    """{{ doc }}"""
    L = _FIXED_L if _FIXED_L else V.shape[1]  # a compile-time constant in the copies of kernels_for
{% if flat %}
    S = uint64(_FIXED_L * _FIXED_L + PAD if _FIXED_L else SS)  # constant in the copies
    oV, oG, oP, oM = uint64(S_V) * S, uint64(S_G) * S, uint64(S_VP) * S, uint64(S_MU) * S
    oN, oC, oX = uint64(S_NP) * S, uint64(S_C) * S, uint64(S_NOISE) * S
    oR, o1, o2, o3 = uint64(S_VREF) * S, uint64(S_S1) * S, uint64(S_S2) * S, uint64(S_SMU2) * S
    oS = uint64(S_GAIN) * S
{% endif %}
    # the row copies (into ring R0, into the delay history) loop to the run-time row length: with
    # L a constant LLVM unrolls them fully, into 64 scalar loads and stores, before its loop
    # vectoriser runs (6.5% of the time at L = 64, benchmarks/profile_loops.py); as loops they
    # become memcpy calls (1.07x, BENCHMARKS.md)
    n_row = V.shape[1]
    h = p0[P_DT]
    VT = p0[P_VT]
    vmax = p0[P_VMAX]
    sq = p0[P_SIGMA] * math.sqrt(h)
    h6 = h / 6.0
    half = 0.5 * h
{% if not flat %}
    delayed = tau_steps > 0.0
    mh = hist.shape[0]
    hslot = (k + 1) % mh
{% endif %}
{% if band %}
    # old V rows y0-4, y0-3 for stage 1 of row y0-3
    for r in range(y0 - 4, y0 - 2):
{% else %}
    # old V rows -4 and -3 (that is L-4, L-3) for stage 1 of row -3
    for r in range(-4, -2):
{% endif %}
        o = r & 3
        yy = r % L
        for x in range(n_row):
            R0[o, x + 1] = V[yy, x]
        _halo(R0, o, L)
    bad = -1
    for i in range({{ "y0 - 3, y1 + 3" if band else "-3, L + 3" }}):
        # ---- stage 1 on row r = i (old V of row i + 1 brought into ring R0 first)
        r = i
{% if band %}
        oq = (r + 1) & 3
        yq = (r + 1) % L
        for x in range(n_row):
            R0[oq, x + 1] = V[yq, x]
        _halo(R0, oq, L)
{% set s1rows %}
y = r % L
o = r & 3
om = (r - 1) & 3
bo = uint64(o) * _LOCROW
{{ stage_loops(1)|trim }}
{%- endset %}
{{ s1rows|trim|indent(8, true) }}
{% else %}
        # (rows -3..-1 are the halo copies of rows L-3..L-1)
        if r <= L - 1:
            # old V of row L is row 0's, kept in the wrap slot before stage 4 overwrote it
            oq = (r + 1) & 3
            if r + 1 == L:
                for x in range(L + 2):
                    R0[oq, x] = R0[_WRAP, x]
            else:
                yq = (r + 1) % L
                for x in range(n_row):
                    R0[oq, x + 1] = V[yq, x]
                _halo(R0, oq, L)
                if r + 1 == 0:
                    for x in range(L + 2):
                        R0[_WRAP, x] = R0[oq, x]
{% set s1rows %}
y = r % L
o = r & 3
om = (r - 1) & 3
bo = uint64(o) * _LOCROW
{{ stage_loops(1)|trim }}
{%- endset %}
{{ s1rows|trim|indent(12, true) }}
{% endif %}
        # ---- stage 2 on row i - 1
        r = i - 1
        if {{ "r >= y0 - 2" if band else "-2 <= r <= L - 1" }}:
{{ rows(2)|trim|indent(12, true) }}
        # ---- stage 3 on row i - 2
        r = i - 2
        if {{ "r >= y0 - 1" if band else "-1 <= r <= L - 1" }}:
{{ rows(3)|trim|indent(12, true) }}
        # ---- stage 4 and finish on row i - 3{{ " (the band's rows: in place, or deferred)" if band }}
        r = i - 3
        if r < {{ "y0" if band else "0" }}:
            continue
        y = {{ "r % L" if band else "r" }}
        o = r & 3
        om = (r - 1) & 3
{% if band %}
        oq = (r + 1) & 3
        bo = uint64(o) * _LOCROW
{% else %}
        bo = uint64(o) * _LOCROW
        oq = _WRAP if r == L - 1 else (r + 1) & 3
{% endif %}
{% if flat %}
        qy = uint64(y * L)
{% else %}
        if delayed:
            _delayed_row(RD, hist, k, tau_steps, 1.0, y, L)
{% endif %}
        nb = 0
{% if band %}
        # the stage-4 block is written twice, for deferred rows (new state into the side buffer,
        # row yo) and for the rest (in place, row y), with fixed arrays in each: choosing the output
        # arrays per row costs reference counting on counters both threads share (BENCHMARKS.md)
        if _deferred(y, y0, y1):  # read by the other bands: its new state waits in the side buffer
            yo = _deferred_slot(y, y0, y1)
{{ finish("Dv, Dg, Dp, Dm", "Dv", "yo")|trim|indent(12, true) }}
            continue
{% endif %}
{{ finish("V, g, Vp, mu", "V", "y")|trim|indent(8, true) }}
    return bad
'''


def _split_args(text: str) -> list[str]:
    """The comma-separated items of ``text`` at bracket depth 0."""
    items, depth, cur = [], 0, []
    for ch in text:
        if ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        if ch == "," and depth == 0:
            items.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    items.append("".join(cur).strip())
    return items


def wrap(line: str, width: int = LINE) -> str:
    """``line`` if it fits in ``width``, else broken after the commas of its first bracketed list
    that runs to the end of the line (a call or a signature; an optional ``:`` after it), the
    continuation lines aligned after the opening bracket, the items packed greedily."""
    if len(line) <= width or '"""' in line or line.lstrip().startswith("#"):
        return line
    start = line.index("(")
    end = line.rstrip(":").rindex(")")
    head, body, tail = line[:start + 1], line[start + 1:end], line[end:]
    lines, cur = [], head
    items = _split_args(body)
    pad = " " * len(head)
    for j, item in enumerate(items):
        piece = item + ("," if j < len(items) - 1 else tail)
        if cur not in (head, pad) and len(cur) + 1 + len(piece) > width:
            lines.append(cur.rstrip())
            cur = pad
        cur += piece if cur in (head, pad) else " " + piece
    lines.append(cur)
    out = "\n".join(lines)
    if max(len(s) for s in lines) > width:
        raise ValueError(f"cannot wrap to {width} columns: {line.strip()}")
    return out


def render() -> str:
    """The text of ``_sweep_bodies.py``: the header, then the three bodies from :data:`TEMPLATE`."""
    import jinja2

    env = jinja2.Environment(trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True,
                             undefined=jinja2.StrictUndefined, autoescape=False)
    tpl = env.from_string(TEMPLATE)
    parts = [HEADER]
    for v in ("step", "flat", "band"):
        name, args = SIGNATURES[v]

        def at(a, v=v):
            return f"Pf[{FLAT[a]} + q]" if v == "flat" else f"{a}[y, x]"

        def ga(a, site=None, at=at):
            # the site's gain alpha s_i where the kernels are compiled for sensitivities
            # (_GAIN, a compile-time constant: sweep.kernels_for), alpha itself elsewhere
            return f"({a} * {site or at('gs')} if _GAIN else {a})"

        text = tpl.render(v=v, step=v == "step", flat=v == "flat", band=v == "band", name=name,
                          args=args, doc=DOCS[v], at=at, ga=ga)
        parts.append("\n" + "\n".join(wrap(s) for s in text.split("\n")))
    return "".join(parts).rstrip("\n") + "\n"


def bytecode(source: str) -> dict[str, tuple]:
    """Per sweep body defined at the top of ``source``: its bytecode, names, local names and
    constants, its docstring left out."""
    top = compile(source, "<sweep bodies>", "exec")
    return {c.co_name: (c.co_code, c.co_names, c.co_varnames, c.co_consts[1:])
            for c in top.co_consts if isinstance(c, types.CodeType) and c.co_name in NAMES}


def main(argv: list[str] | None = None) -> int:
    """Write :data:`TARGET`; ``--check``: exit 1 if it differs from the template's output;
    ``--compare OLD.py``: exit 1 unless the bodies in OLD.py have the template's bytecode."""
    argv = sys.argv[1:] if argv is None else argv
    text = render()
    if "--compare" in argv:
        old = bytecode(Path(argv[argv.index("--compare") + 1]).read_text())
        new = bytecode(text)
        for name in NAMES:
            print(f"{name}: {'same bytecode' if old.get(name) == new[name] else 'DIFFERENT'}")
        return 0 if all(old.get(name) == new[name] for name in NAMES) else 1
    if "--check" in argv:
        same = TARGET.read_text() == text
        print(f"{TARGET.name}: {'up to date' if same else 'differs from the template'}")
        return 0 if same else 1
    TARGET.write_text(text)
    print(f"wrote {TARGET}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
