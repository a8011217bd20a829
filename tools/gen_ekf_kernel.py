"""Generate ``src/pixelpath/estimation/_ekf_kernel.py``: the EKF's covariance algebra written out.

    python tools/gen_ekf_kernel.py > src/pixelpath/estimation/_ekf_kernel.py
    python tools/gen_ekf_kernel.py --c > src/ckernel/ekf_gen.h

The second form writes the same functions in C for the compiled kernel (``pixelpath._ckernel``):
each line is the Python line with the same operations in the same order, so that, compiled without
floating-point contraction, it gives the same floats.

A few lines of symbolic bookkeeping (no computer algebra needed): matrices whose entries are
either zero, one, or a name, multiplied with the zeros and ones dropped. The covariance is kept as
its 21 upper-triangle entries; the output uses only ``+ - * /``, so the same code runs on Python
floats (one robot) and on ``(R,)`` arrays (many robots). docs/math.md §11 has the model; a test
checks the generated code against dense numpy algebra.
"""

from __future__ import annotations

import re

N = 6
IDX = [(i, j) for i in range(N) for j in range(i, N)]
P_NAMES = [f"p{i}{j}" for i, j in IDX]


def p(i: int, j: int) -> str:
    return f"p{min(i, j)}{max(i, j)}"


def mul(a: str | None, b: str | None) -> str | None:
    if a is None or b is None:
        return None
    if a == "1":
        return b
    if b == "1":
        return a
    return f"{a} * {b}"


def total(terms: list[str | None]) -> str:
    t = [x for x in terms if x is not None]
    return " + ".join(t) if t else "0.0"


# F over one piece (state u, v, phi, nu, k, b); None = 0, "1" = 1, names are locals of the kernel
F: dict[tuple[int, int], str] = {(i, i): "1" for i in range(N)}
F.update(
    {
        (0, 2): "f02",
        (1, 2): "f12",
        (0, 3): "f03",
        (1, 3): "f13",
        (0, 4): "f04",
        (1, 4): "f14",
        (0, 5): "f05",
        (1, 5): "f15",
        (2, 5): "f25",
        (3, 3): "f33",
        (3, 4): "f34",
    }
)


def predict() -> str:
    out = [
        "def predict_cov(",
        "    P: tuple[Any, ...],",
        "    jeu: Any, jev: Any, jpu: Any, jpv: Any, nu1: Any, tau: Any, a: Any, nuc: Any, on: Any,",
        "    qn: Any, qw: Any, qp: Any, qk: Any, qb: Any,",
        ") -> tuple[Any, ...]:",
        '    """F P F^T + Q over one piece (docs/math.md §11): the 21 entries of the new P.',
        "",
        "    ``je``/``jp``: J(c) e and J(c) e_perp [px/m]; ``nu1`` the speed over the piece [m/s],",
        "    ``tau`` its length [s], ``a`` the lag factor of a command boundary (0: none), ``nuc`` the",
        "    commanded speed, ``on`` 1 when the command is not a stop; ``qn`` speed-noise variance at",
        "    the boundary, ``qw`` heading-increment variance, ``qp`` position, ``qk``/``qb`` the",
        "    random walks' variance increments.",
        '    """',
        "    " + ", ".join(P_NAMES) + " = P",
        "    h = nu1 * tau",
        "    f02, f12 = h * jpu, h * jpv",
        "    g = tau * (1.0 - a)",
        "    f03, f13 = g * jeu, g * jev",
        "    g = tau * a * nuc",
        "    f04, f14 = g * jeu, g * jev",
        "    g = on * h * tau * 0.5",
        "    f05, f15 = g * jpu, g * jpv",
        "    f25 = on * tau",
        "    f33, f34 = 1.0 - a, a * nuc",
        "    gnu, gnv = tau * jeu, tau * jev",
        "    gwu, gwv = 0.5 * h * jpu, 0.5 * h * jpv",
    ]
    # F P F^T (upper triangle) + Q, through M = F P (only the entries used)
    gn = {0: "gnu", 1: "gnv", 3: "1"}
    gw = {0: "gwu", 1: "gwv", 2: "1"}
    diag = {0: "qp", 1: "qp", 4: "qk", 5: "qb"}
    res = []
    for i, j in IDX:
        terms = [mul(f"m{i}{k}", F.get((j, k))) for k in range(N)]
        if i in gn and j in gn:
            terms.append(mul("qn", mul(gn[i], gn[j])))
        if i in gw and j in gw:
            terms.append(mul("qw", mul(gw[i], gw[j])))
        if i == j and i in diag:
            terms.append(diag[i])
        res.append(total(terms))
    for i in range(N):
        for j in range(N):
            if any(re.search(rf"\bm{i}{j}\b", r) for r in res):
                terms = [mul(F.get((i, k)), p(k, j)) for k in range(N)]
                out.append(f"    m{i}{j} = {total(terms)}")
    out.append("    return (")
    out.extend(f"        {r}," for r in res)
    out.append("    )")
    return "\n".join(out)


def update(name: str, cols: list[int], doc: list[str], args: str, gains: list[str]) -> str:
    """x += K innov, P -= K (P H^T)^T with P H^T = the listed columns (scaled by the caller)."""
    out = [f"def {name}(", "    P: tuple[Any, ...],", f"    {args},", ") -> tuple[Any, ...]:"]
    out.append('    """' + doc[0])
    out.extend("    " + d if d else "" for d in doc[1:])
    out.append('    """')
    out.append("    " + ", ".join(P_NAMES) + " = P")
    out.extend("    " + g for g in gains)
    dx, pn = [], []
    for i in range(N):
        dx.append(f"k{i}")
    for i, j in IDX:
        if len(cols) == 2:
            pn.append(f"p{i}{j} - (k{i}a * {p(cols[0], j)} + k{i}b * {p(cols[1], j)})")
        else:
            pn.append(f"p{i}{j} - k{i}a * {p(cols[0], j)}")
    out.append("    return (")
    out.extend(f"        {x}," for x in dx + pn)
    out.append("    )")
    return "\n".join(out)


def update_position() -> str:
    gains = []
    for i in range(N):
        gains.append(f"k{i}a = {p(i, 0)} * i00 + {p(i, 1)} * i01")
        gains.append(f"k{i}b = {p(i, 0)} * i01 + {p(i, 1)} * i11")
        gains.append(f"k{i} = k{i}a * iu + k{i}b * iv")
    return update(
        "update_position",
        [0, 1],
        [
            "Position update (H = [I 0]); S^-1 = [[i00, i01], [i01, i11]], innovation (iu, iv).",
            "",
            "Returns the six state increments, then the 21 entries of the new P.",
        ],
        "i00: Any, i01: Any, i11: Any, iu: Any, iv: Any",
        gains,
    )


def update_heading() -> str:
    gains = ["g = hphi * hphi * sinv"]
    for i in range(N):
        gains.append(f"k{i}a = {p(i, 2)} * g")
        gains.append(f"k{i} = {p(i, 2)} * hphi * sinv * innov")
    return update(
        "update_heading",
        [2],
        [
            "Heading update (H = hphi e_phi), S^-1 = sinv, innovation innov [rad].",
            "",
            "Returns the six state increments, then the 21 entries of the new P.",
        ],
        "hphi: Any, sinv: Any, innov: Any",
        gains,
    )


HEADER = '''"""Generated by ``tools/gen_ekf_kernel.py``; do not edit by hand.

The EKF's covariance algebra (docs/math.md §11) on the 21 upper-triangle entries of P, ordered
p00, p01, ..., p05, p11, ..., p55 over the state (u, v, phi, nu, k, b). Only ``+ - * /``: the same
code runs on Python floats and on ``(R,)`` arrays. A test checks it against dense numpy algebra.
"""

# fmt: off
from __future__ import annotations

from typing import Any

__all__ = ["predict_cov", "update_heading", "update_position"]
'''

C_HEADER = """/* Generated by tools/gen_ekf_kernel.py --c; do not edit by hand.
 *
 * The functions of src/pixelpath/estimation/_ekf_kernel.py in C, line for line (the same operations
 * in the same order): P is the 21 upper-triangle entries, out receives the Python function's tuple
 * (it may alias P: every entry of P is read first). */
#ifndef PIXELPATH_EKF_GEN_H
#define PIXELPATH_EKF_GEN_H
"""


def to_c(source: str) -> str:
    """One generated Python function (the text above) as a C function writing its tuple to out."""
    lines = source.splitlines()
    name = lines[0].split("(")[0].removeprefix("def ").strip()
    end = next(i for i, line in enumerate(lines) if line.startswith(")"))
    args: list[str] = []
    for line in lines[1:end]:
        if line.strip().startswith("P:"):
            continue
        for part in line.split(","):
            arg = part.split(":")[0].strip()
            if arg:
                args.append(arg)
    body = [line.strip() for line in lines[end + 1 :]]
    i = 0
    out = [f"static void {name}_c(const double *P, " + ", ".join(f"double {a}" for a in args)]
    out[0] += ", double *out) {"
    while i < len(body):
        line = body[i]
        i += 1
        if not line or line.startswith('"""') or not ("=" in line or line.startswith("return")):
            if line.startswith('"""') and not (line.endswith('"""') and len(line) > 3):
                while not body[i].endswith('"""'):
                    i += 1
                i += 1
            continue
        if line.endswith("= P"):
            names = [n.strip() for n in line[: -len("= P")].split(",")]
            out.extend(f"    const double {n} = P[{k}];" for k, n in enumerate(names))
            continue
        if line == "return (":
            k = 0
            while body[i] != ")":
                out.append(f"    out[{k}] = {body[i].rstrip(',')};")
                k += 1
                i += 1
            break
        lhs, rhs = (s.strip() for s in line.split("=", 1))
        targets = [s.strip() for s in lhs.split(",")]
        values = [s.strip() for s in rhs.split(",")] if len(targets) > 1 else [rhs]
        for target, value in zip(targets, values, strict=True):
            out.append(
                f"    double {target} = {value};"
                if target not in _DECLARED
                else f"    {target} = {value};"
            )
            _DECLARED.add(target)
    out.append("}")
    _DECLARED.clear()
    return "\n".join(out)


_DECLARED: set[str] = set()

if __name__ == "__main__":
    import sys

    parts = (predict(), update_position(), update_heading())
    if sys.argv[1:] == ["--c"]:
        print(C_HEADER)
        for part in parts:
            print(to_c(part))
            print()
        print("#endif")
    else:
        print(HEADER)
        for part in parts:
            print()
            print(part)
