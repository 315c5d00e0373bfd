"""NIST StRD nonlinear regression problems: reader, models with sympy-derived Jacobians, LRE.

Used by tests/test_nist.py and benchmarks/nist_lm.py. The files (../shared/data/nist_strd/) are
read as NIST wrote them: line numbers for start values, certified values and data come from each
file's header; certified values are kept as strings to count their significant digits.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import sympy as sym

# The model of each problem, y = f(x; b) (Nelson: log(y) = f(x1, x2; b)), as printed in its file.
MODELS = {
    "Misra1a": "b1*(1-exp(-b2*x))",
    "Chwirut2": "exp(-b1*x)/(b2+b3*x)",
    "Chwirut1": "exp(-b1*x)/(b2+b3*x)",
    "Lanczos3": "b1*exp(-b2*x) + b3*exp(-b4*x) + b5*exp(-b6*x)",
    "Gauss1": "b1*exp(-b2*x) + b3*exp(-(x-b4)**2/b5**2) + b6*exp(-(x-b7)**2/b8**2)",
    "Gauss2": "b1*exp(-b2*x) + b3*exp(-(x-b4)**2/b5**2) + b6*exp(-(x-b7)**2/b8**2)",
    "DanWood": "b1*x**b2",
    "Misra1b": "b1*(1-(1+b2*x/2)**(-2))",
    "Kirby2": "(b1 + b2*x + b3*x**2)/(1 + b4*x + b5*x**2)",
    "Hahn1": "(b1+b2*x+b3*x**2+b4*x**3)/(1+b5*x+b6*x**2+b7*x**3)",
    "Nelson": "b1 - b2*x1*exp(-b3*x2)",
    "MGH17": "b1 + b2*exp(-x*b4) + b3*exp(-x*b5)",
    "Lanczos1": "b1*exp(-b2*x) + b3*exp(-b4*x) + b5*exp(-b6*x)",
    "Lanczos2": "b1*exp(-b2*x) + b3*exp(-b4*x) + b5*exp(-b6*x)",
    "Gauss3": "b1*exp(-b2*x) + b3*exp(-(x-b4)**2/b5**2) + b6*exp(-(x-b7)**2/b8**2)",
    "Misra1c": "b1*(1-(1+2*b2*x)**(-1/2))",
    "Misra1d": "b1*b2*x*((1+b2*x)**(-1))",
    "Roszman1": "b1 - b2*x - atan(b3/(x-b4))/pi",
    "ENSO": ("b1 + b2*cos(2*pi*x/12) + b3*sin(2*pi*x/12) + b5*cos(2*pi*x/b4) + b6*sin(2*pi*x/b4)"
             " + b8*cos(2*pi*x/b7) + b9*sin(2*pi*x/b7)"),
    "MGH09": "b1*(x**2+x*b2)/(x**2+x*b3+b4)",
    "Thurber": "(b1 + b2*x + b3*x**2 + b4*x**3)/(1 + b5*x + b6*x**2 + b7*x**3)",
    "BoxBOD": "b1*(1-exp(-b2*x))",
    "Rat42": "b1/(1+exp(b2-b3*x))",
    "MGH10": "b1*exp(b2/(x+b3))",
    "Eckerle4": "(b1/b2)*exp(-(x-b3)**2/(2*b2**2))",
    "Rat43": "b1/((1+exp(b2-b3*x))**(1/b4))",
    "Bennett5": "b1*(b2+x)**(-1/b3)",
}


@dataclass
class NistProblem:
    name: str
    level: str
    x: np.ndarray          # (m,) or (m, 2) for Nelson
    y: np.ndarray          # (m,) response (Nelson: log y)
    starts: tuple          # (start 1, start 2), each (p,)
    certified: np.ndarray  # (p,)
    certified_text: tuple  # certified values as printed (for significant digits)
    certified_rss: float

    @property
    def p(self) -> int:
        return self.certified.size

    def residual(self, b):
        return _funcs(self.name)[0](self.x, b) - self.y

    def jacobian(self, b):
        return _funcs(self.name)[1](self.x, b)


def _section(lines, label):
    for line in lines[:12]:
        m = re.search(label + r"\s*\(lines\s+(\d+)\s+to\s+(\d+)\)", line)
        if m:
            return int(m.group(1)), int(m.group(2))
    raise ValueError(f"no '{label}' line numbers in the header")


def read_problem(path: Path) -> NistProblem:
    lines = Path(path).read_text().splitlines()
    name = Path(path).stem
    s0, _ = _section(lines, "Starting Values")
    c0, c1 = _section(lines, "Certified Values")
    d0, d1 = _section(lines, "Data")
    level = next((m.group(1) for ln in lines for m in [re.search(r"(Lower|Average|Higher)\s+Level of Difficulty", ln)] if m), "?")
    p = len(re.findall(r"^\s*b\d+\s*=", "\n".join(lines[s0 - 1:c1]), flags=re.M))
    start1, start2, cert, cert_txt = [], [], [], []
    for ln in lines[s0 - 1:s0 - 1 + p]:
        fields = ln.split("=")[1].split()
        start1.append(float(fields[0]))
        start2.append(float(fields[1]))
        cert.append(float(fields[2]))
        cert_txt.append(fields[2])
    rss = next(float(ln.split(":")[1].split()[0]) for ln in lines[c0 - 1:c1] if "Residual Sum of Squares" in ln)
    data = np.array([[float(v) for v in ln.split()] for ln in lines[d0 - 1:d1] if ln.strip()])
    y = data[:, 0]
    x = data[:, 1:] if data.shape[1] > 2 else data[:, 1]
    if name == "Nelson":
        y = np.log(y)
    return NistProblem(name, level, x, y, (np.array(start1), np.array(start2)), np.array(cert),
                       tuple(cert_txt), rss)


@lru_cache(maxsize=None)
def _funcs(name: str):
    """Model f(x, b) and its Jacobian df/db, lambdified from the sympy expression."""
    expr_text = MODELS[name]
    p = max(int(v) for v in re.findall(r"b(\d+)", expr_text))
    bs = sym.symbols(f"b1:{p + 1}")
    if name == "Nelson":
        x1, x2 = sym.symbols("x1 x2")
        local = {f"b{i + 1}": bs[i] for i in range(p)} | {"x1": x1, "x2": x2}
        expr = sym.sympify(expr_text, locals=local)
        f = sym.lambdify((x1, x2, bs), expr, "numpy")
        jac = [sym.lambdify((x1, x2, bs), sym.diff(expr, b), "numpy") for b in bs]

        def model(x, b):
            return np.broadcast_to(f(x[:, 0], x[:, 1], b), (x.shape[0],)).astype(float)

        def jacobian(x, b):
            return np.stack([np.broadcast_to(j(x[:, 0], x[:, 1], b), (x.shape[0],)) for j in jac], axis=1).astype(float)
        return model, jacobian
    x = sym.Symbol("x")
    local = {f"b{i + 1}": bs[i] for i in range(p)} | {"x": x}
    expr = sym.sympify(expr_text, locals=local)
    f = sym.lambdify((x, bs), expr, "numpy")
    jac = [sym.lambdify((x, bs), sym.diff(expr, b), "numpy") for b in bs]

    def model(xv, b):
        return np.broadcast_to(f(xv, b), xv.shape).astype(float)

    def jacobian(xv, b):
        return np.stack([np.broadcast_to(j(xv, b), xv.shape) for j in jac], axis=1).astype(float)
    return model, jacobian


def significant_digits(text: str) -> int:
    mantissa = text.lower().split("e")[0].replace("-", "").replace("+", "").replace(".", "").lstrip("0")
    return len(mantissa)


def lre(estimate, problem: NistProblem) -> float:
    """Log relative error: min over parameters of -log10(|b - c| / |c|), capped at each value's digits."""
    out = []
    for b, c, txt in zip(np.asarray(estimate, float), problem.certified, problem.certified_text):
        cap = float(significant_digits(txt))
        if not np.isfinite(b):
            out.append(0.0)
            continue
        rel = abs(b - c) / abs(c)
        out.append(cap if rel == 0 else min(cap, max(0.0, -math.log10(rel))))
    return min(out)


def load_all(folder: Path) -> list[NistProblem]:
    return [read_problem(folder / f"{name}.dat") for name in MODELS]
