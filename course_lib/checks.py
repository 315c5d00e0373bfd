"""Exercise checks: a verdict and one short message a student can act on (side wing).

Every check prints one message and returns a :class:`Verdict`. The message says whether the answer
is right and, when it is not, *what kind* of wrong it is: not answered yet, not a number, the wrong
shape, transposed, the sign flipped, off by a power of ten (a unit: mm against m), close but
outside the tolerance (rounding too coarse), or a known likely mistake with its hint. It never
shows the expected value, so the feedback cannot be copied back as the answer (:func:`leaks` is
the test of that). A check never raises on a student's answer and never writes to stderr
(nbgrader gives 0 to a grade cell that writes there). It accepts any numeric type or shape that
means the same thing (list, tuple, numpy scalar, array).

    >>> v = check_value("range", 1520.0, 1.52, unit="km",
    ...                 mistakes=[(1520.0, "did you give the range in metres?")])
    ✗ range: you gave 1520 km, which is not right (tolerance 1e-06 relative). Hint: did you give the range in metres?

One engine words each mistake the same way for every check of the kit (:func:`scale_hint`,
:data:`SIGN_HINT`, :data:`ROUNDED_HINT`). :func:`find_values` is the one scanner that looks for a
value in any copyable form (1-6 decimals, significant digits, scientific notation, inside a list
or a matrix): the tests of the checks' messages and of the student edition both use it.
"""
from __future__ import annotations

import functools
import math
import re
import sys
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

import numpy as np

OK_MARK = "✓"
BAD_MARK = "✗"
TODO_MARK = "○"
NOT_ANSWERED = "not answered yet"
SIGN_HINT = "the sign is wrong (check the direction of a difference, or the residual r = h(x) - z)."
ROUNDED_HINT = ("right method, but rounded too coarsely or approximated somewhere: keep all digits in the "
                "intermediate results.")
TRANSPOSED_HINT = "your matrix is the transpose of the right one (rows and columns swapped)."


def scale_hint(k: int, unit: str = "") -> str:
    """The words for an answer off by 10^k (k != 0): "your answer is 1000 times too large: check the units ..."."""
    size = "large" if k > 0 else "small"
    times = {1: "10", 2: "100", 3: "1000", 6: "a million", 9: "a billion"}.get(abs(k), f"10^{abs(k)}")
    prefix = {2: "centi", 3: "milli", 6: "micro", 9: "nano"}.get(abs(k))
    base = unit.split("/")[0].split("^")[0].strip() if unit else ""
    names = {"m": "metres", "s": "seconds", "rad": "radians", "px": "pixels"}
    if prefix and base in names:
        pair = f" ({prefix}{names[base]} against {names[base]})"
    elif prefix:
        pair = f" (a {prefix}- unit against the base unit?)"
    else:
        pair = ""
    return f"your answer is {times} times too {size}: check the units{pair}."


@dataclass
class Verdict:
    """Result of a check: `ok`, the `message` printed, and a `score` in [0, 1]."""

    ok: bool
    message: str
    score: float = field(default=None)  # type: ignore[assignment]
    answered: bool = True

    def __post_init__(self):
        if self.score is None:
            self.score = 1.0 if self.ok else 0.0

    def __bool__(self) -> bool:
        return bool(self.ok)

    def _ipython_display_(self):  # the message was printed already: show nothing twice
        return None

    def __repr__(self) -> str:
        return f"Verdict(ok={self.ok}, score={self.score})"


def emit(ok: bool, text: str, quiet: bool = False, score: float | None = None, *, answered: bool = True) -> Verdict:
    """Print `text` behind the verdict's mark (unless quiet) and return the Verdict."""
    mark = OK_MARK if ok else (BAD_MARK if answered else TODO_MARK)
    message = f"{mark} {text}"
    if not quiet:
        print(message)
    return Verdict(ok, message, score, answered)


_emit = emit  # the name used inside this module


def not_answered(name: str, first_hint: str = "", quiet: bool = False) -> Verdict:
    """The verdict for an answer still at its placeholder ``...``: a nudge, not an error."""
    text = f"{name}: {NOT_ANSWERED} (replace the ... with your answer)."
    if first_hint:
        text += f" Hint: {first_hint}"
    return emit(False, text, quiet, 0.0, answered=False)


def fmt(x: Any, digits: int = 6) -> str:
    """Format a number or array compactly with `digits` significant digits."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 0:
        v = float(arr)
        return f"{v:.{digits}g}"
    with np.printoptions(precision=digits, suppress=False, floatmode="maxprec"):
        text = np.array2string(arr.round(12), separator=", ", formatter={"float_kind": lambda v: f"{v:.{digits}g}"},
                               max_line_width=10_000)
    return " ".join(text.split())


def to_numbers(given: Any, expected_shape: tuple | None = None):
    """Return `given` as a float array, or (None, reason) when it is not numeric."""
    if given is None:
        return None, "nothing (None): did you assign your answer to the variable?"
    if given is Ellipsis:
        return None, "... (the placeholder is still there)"
    if isinstance(given, str):
        return None, f"the text {given!r}; a number is expected"
    if callable(given):
        return None, f"a function ({getattr(given, '__name__', 'callable')}); call it and give its value"
    try:
        arr = np.asarray(given, dtype=float)
    except (TypeError, ValueError):
        return None, f"a {type(given).__name__}, which is not a number"
    if expected_shape is not None and _same_layout(arr.shape, tuple(expected_shape)):
        arr = arr.reshape(expected_shape)
    if arr.size and not np.all(np.isfinite(arr)):
        return None, f"{fmt(arr)}, which contains NaN or inf"
    return arr, None


def _same_layout(shape: tuple, expected_shape: tuple) -> bool:
    """True when an array of `shape` means the same as one of `expected_shape`: the same numbers in the
    same layout up to singleton axes ([x] for x, a flat vector for a column). A 1 x 2 row given
    for a 2 x 1 column is not the same layout (nor any other reordering of two real axes)."""
    if int(np.prod(shape)) != int(np.prod(expected_shape)):
        return False
    real = tuple(n for n in shape if n != 1)
    real_expected = tuple(n for n in expected_shape if n != 1)
    if real != real_expected:
        return False
    if len(shape) >= 2 and len(expected_shape) >= 2 and len(real) == 1:
        while len(shape) > len(expected_shape) and shape[0] == 1:   # [[[a], [b]]] for [[a], [b]]
            shape = shape[1:]
        while len(expected_shape) > len(shape) and expected_shape[0] == 1:
            expected_shape = expected_shape[1:]
        return [n != 1 for n in shape] == [n != 1 for n in expected_shape]  # row against column
    return True


Mistake = tuple  # (wrong_value or predicate(given_array) -> bool, hint)


def _close(a: np.ndarray, b: np.ndarray, rtol: float, atol: float) -> bool:
    try:
        return a.shape == b.shape and bool(np.allclose(a, b, rtol=rtol, atol=atol))
    except (TypeError, ValueError):
        return False


def _is_rounding(arr: np.ndarray, exp: np.ndarray) -> bool:
    """True when `arr` is `exp` rounded or cut to fewer significant digits or decimals (1 to 8)."""
    for d in range(1, 9):
        for cut in (np.round, np.trunc):
            scale = 10.0 ** (d - 1 - np.floor(np.log10(np.where(exp != 0, np.abs(exp), 1.0))))
            for candidate in (cut(exp * scale) / scale, cut(exp * 10.0 ** d) / 10.0 ** d):
                if np.all((candidate != 0) | (exp == 0)) and _close(arr, candidate, 1e-12, 0.0):
                    return True
    return False


def diagnose(arr: np.ndarray, expected: np.ndarray, *, rtol: float, atol: float, unit: str = "",
             halves: bool = False) -> str:
    """What kind of wrong `arr` is against `expected`, in words that never contain the expected value.

    Tried in order: transposed, sign, entries reversed, a power of ten (a unit prefix), degrees for
    radians (only where the unit is an angle), a factor of 2 (only with ``halves``, where a 1/2 is a
    likely slip), rounded too coarsely (the expected value cut to fewer digits, or within 100 times
    the tolerance), which entries are wrong (vectors); "" when nothing fits.
    """
    arr = np.asarray(arr, dtype=float)
    exp = np.asarray(expected, dtype=float)
    loose_r, loose_a = max(rtol, 1e-6), atol
    if arr.ndim == 2 and arr.shape == exp.shape[::-1] and _close(arr.T, exp, loose_r, loose_a):
        return TRANSPOSED_HINT
    if arr.shape != exp.shape:
        return ""
    if np.any(exp != 0) and _close(-arr, exp, loose_r, loose_a):
        return SIGN_HINT
    if exp.ndim == 1 and exp.size > 1 and _close(arr[::-1], exp, loose_r, loose_a):
        return "the entries are in the reverse order."
    nz = exp != 0
    if np.any(nz) and np.all((arr[nz] != 0)):
        ratio = arr[nz] / exp[nz]
        if np.all(ratio > 0) and np.allclose(ratio, ratio.flat[0], rtol=1e-3):
            r = float(ratio.flat[0])
            p = math.log10(r)
            k = round(p)
            if k in (-9, -6, -3, -2, 2, 3, 6, 9) and abs(p - k) < 1e-3:
                return scale_hint(k, unit)
            angle = any(w in unit for w in ("rad", "deg"))
            for factor, words, allowed in (
                    (2.0, "your answer is 2 times too large: a 1/2 missing, or a 2 too many?", halves),
                    (0.5, "your answer is half the right one: a 2 missing, or a 1/2 too many?", halves),
                    (180 / math.pi, "degrees where radians are expected.", angle),
                    (math.pi / 180, "radians where degrees are expected.", angle)):
                if allowed and abs(r - factor) < 1e-3 * factor:
                    return words
    tol_each = atol + rtol * np.abs(exp)
    within_100 = np.abs(arr - exp) <= 100 * np.maximum(tol_each, 1e-12 * np.maximum(np.abs(exp), 1e-300))
    if np.all(within_100) or _is_rounding(arr, exp):
        return ROUNDED_HINT
    if exp.ndim == 1 and 1 < exp.size <= 12:
        bad = [i for i in range(exp.size) if not np.isclose(arr[i], exp[i], rtol=rtol, atol=atol)]
        if len(bad) < exp.size:
            which = f"entry {bad[0]} is" if len(bad) == 1 else "entries " + ", ".join(map(str, bad)) + " are"
            return f"{which} wrong (counting from 0), the others are right."
    return ""


def check_value(name: str, given: Any, expected: Any, *, unit: str = "", rtol: float = 1e-6,
                atol: float = 0.0, mistakes: Iterable[Mistake] = (), hint: str = "", halves: bool = False,
                quiet: bool = False) -> Verdict:
    """Check a number or array against the expected value within rtol/atol.

    `mistakes` lists likely wrong answers: pairs (wrong_value, hint) or (predicate, hint), where the
    predicate gets the given value as a float array. The first that matches gives its hint;
    otherwise :func:`diagnose` names the kind of error (``halves``: a factor of 2 is a likely slip
    here), and `hint` is the fallback. The shape must mean the same as the expected one (a 1 x 2 row
    is not a 2 x 1 column). The message never contains the expected value.
    """
    exp = np.asarray(expected, dtype=float)
    if given is Ellipsis:
        return not_answered(name, hint, quiet)
    arr, reason = to_numbers(given, exp.shape)
    u = f" {unit}" if unit else ""
    tol_text = _tol_text(rtol, atol, unit)
    if arr is None:
        return emit(False, f"{name}: you gave {reason}.", quiet)
    if arr.shape != exp.shape:
        tip = _match_mistake(arr, mistakes, rtol, atol) or diagnose(arr, exp, rtol=rtol, atol=atol)
        text = f"{name}: expected {exp.size} number(s) of shape {exp.shape}, you gave shape {arr.shape}."
        return emit(False, text + (f" Hint: {tip}" if tip else ""), quiet)
    if np.allclose(arr, exp, rtol=rtol, atol=atol):
        return emit(True, f"{name} = {fmt(arr)}{u}: correct (within {tol_text}).", quiet)
    tip = (_match_mistake(arr, mistakes, rtol, atol)
           or diagnose(arr, exp, rtol=rtol, atol=atol, unit=unit, halves=halves) or hint)
    text = f"{name}: you gave {fmt(arr)}{u}, which is not right (tolerance {tol_text})."
    if tip:
        text += f" Hint: {tip}"
    return emit(False, text, quiet)


def _tol_text(rtol: float, atol: float, unit: str) -> str:
    parts = []
    if rtol:
        parts.append(f"{rtol:g} relative")
    if atol:
        parts.append(f"{atol:g}{' ' + unit if unit else ''}")
    return " + ".join(parts) if parts else "exact"


def _match_mistake(arr: np.ndarray, mistakes: Iterable[Mistake], rtol: float, atol: float) -> str:
    for wrong, tip in mistakes:
        try:
            if callable(wrong):
                hit = bool(wrong(arr))
            else:
                w = np.asarray(wrong, dtype=float)
                hit = _same_layout(arr.shape, w.shape) and np.allclose(arr.reshape(w.shape), w, rtol=max(rtol, 1e-6),
                                                                        atol=atol)
        except Exception:  # a student's odd value must never crash the check
            hit = False
        if hit:
            return tip
    return ""


class _Watch:
    """Notices, while a student's function runs, a call of any of the `forbidden` functions (through
    any name, alias, wrapper or bound method: their code objects are watched)."""

    def __init__(self, forbidden: Sequence[Callable]):
        self.codes = {c for c in (_code_of(f) for f in forbidden) if c is not None}
        self.hit = None

    def __enter__(self):
        self.previous = sys.getprofile()
        if self.codes:
            sys.setprofile(self._profile)
        return self

    def _profile(self, frame, event, arg):
        if event == "call" and self.hit is None and frame.f_code in self.codes:
            self.hit = frame.f_code.co_qualname

    def __exit__(self, *exc):
        sys.setprofile(self.previous)
        return False


def _code_of(f):
    f = getattr(f, "__func__", f)
    return getattr(f, "__code__", None)


def check_function(name: str, func: Callable, cases: Sequence[tuple], *, unit: str = "",
                   rtol: float = 1e-6, atol: float = 0.0, mistakes: Sequence[tuple] = (),
                   forbidden: Sequence[Callable] = (), case_help: str = "", hint: str = "",
                   quiet: bool = False) -> Verdict:
    """Call a student's function on `cases` = [(args tuple, expected), ...]; score = fraction passed.

    Exceptions raised by the student's function are reported as messages, never re-raised.
    `mistakes` = [(wrong_function, hint), ...]: a wrong function that reproduces the student's
    outputs on every case gives its hint. `forbidden` are the library functions the exercise asks
    to write: handing one in, or a function that calls one, is refused with their name. The first
    failing case is printed in full precision (arrays too large for one line by their shape, with
    `case_help`, e.g. ``yourturn.case("02.my_wls", i)``, to get them). The expected outputs are
    never shown.
    """
    if func is Ellipsis:
        return not_answered(name, hint, quiet)
    if not callable(func):
        return emit(False, f"{name}: expected a function (def ...), you gave {type(func).__name__}.", quiet, 0.0)
    passed, outputs, first_failure, first_tip = 0, [], "", ""
    for i, (args, expected) in enumerate(cases):
        with _Watch(forbidden) as watch:
            try:
                got = func(*args)
            except Exception as exc:  # report, do not raise
                got, error = None, exc
            else:
                error = None
        if watch.hit or _code_of(func) in watch.codes:
            used = watch.hit or _code_of(func).co_qualname
            return emit(False, f"{name}: your function uses {used}, the library function this exercise asks you "
                               "to write yourself. Write it from the formula (numpy is fine).", quiet, 0.0)
        where = f"test case {i}: {name}{_args_text(args, i, case_help)}"
        if error is not None:
            outputs.append(None)
            if not first_failure:
                first_failure = f"{where} raised {type(error).__name__}: {error}"
            continue
        arr, reason = to_numbers(got, np.shape(expected))
        outputs.append(arr)
        exp = np.asarray(expected, dtype=float)
        if arr is not None and arr.shape == exp.shape and np.allclose(arr, exp, rtol=rtol, atol=atol):
            passed += 1
        elif not first_failure:
            shown = reason if arr is None else f"{fmt(arr)}{' ' + unit if unit else ''}"
            first_failure = f"{where} returned {shown}, which is not right"
            if arr is not None:
                first_tip = diagnose(arr, exp, rtol=rtol, atol=atol, unit=unit)
    n = len(cases)
    score = passed / n if n else 0.0
    if passed == n:
        return emit(True, f"{name}: all {n} test cases pass.", quiet, 1.0)
    tip = _matching_function(mistakes, cases, outputs, rtol, atol) or first_tip or hint
    text = f"{name}: {passed} of {n} test cases pass. First failure, {first_failure}."
    return emit(False, text + (f" Hint: {tip}" if tip else ""), quiet, score)


def _matching_function(mistakes, cases, outputs, rtol: float, atol: float) -> str:
    for wrong_fn, tip in mistakes:
        try:
            same = all(out is not None and np.allclose(out, np.asarray(wrong_fn(*args), float), rtol=max(rtol, 1e-6),
                                                       atol=atol)
                       for (args, _), out in zip(cases, outputs))
        except Exception:
            same = False
        if same and outputs:
            return tip
    return ""


def _args_text(args: tuple, i: int = 0, case_help: str = "") -> str:
    texts = [_arg_text(a) for a in args]
    text = "(" + ", ".join(texts) + ")"
    if case_help and any(t.startswith("<array") for t in texts):
        text += f" (its arguments in full: {case_help.replace('i)', f'{i})')})"
    return text


def _arg_text(a) -> str:
    """A number or a short vector in full precision (to reproduce the case); a larger array by its shape."""
    if not _is_number(a):
        return type(a).__name__
    arr = np.asarray(a, dtype=float)
    if arr.size > 6 or arr.ndim > 1:
        return f"<array of shape {arr.shape}>"
    if arr.ndim == 0:
        return repr(float(arr))
    return "[" + ", ".join(repr(float(v)) for v in arr) + "]"


def _is_number(a) -> bool:
    try:
        np.asarray(a, dtype=float)
        return True
    except (TypeError, ValueError):
        return False


def _norm_choice(v):
    if isinstance(v, str):
        return "".join(v.lower().replace("-", " ").replace("_", " ").split())  # "tri-diagonal" = "tridiagonal"
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    return v


def check_choice(name: str, given: Any, expected: Any, *, accept: Iterable = (), explanations: dict | None = None,
                 hint: str = "", quiet: bool = False) -> Verdict:
    """A multiple-choice or one-word answer (a letter, a word, an integer).

    Case, spaces, hyphens and underscores don't matter ("block tri-diagonal" is "block tridiagonal"). `accept` lists other right answers (a
    synonym: "block tridiagonal" for "banded"); `explanations` maps wrong choices to a hint (keys
    are matched the same forgiving way). A list or set given where one choice is asked gets a
    message, not an error. The right choice is never named in a wrong answer's message.
    """
    if given is Ellipsis:
        return not_answered(name, hint, quiet)
    if isinstance(given, (list, tuple, set, frozenset, np.ndarray)):
        return emit(False, f"{name}: give one choice (a single letter or word), you gave a "
                           f"{type(given).__name__} of {len(given)}.", quiet)
    if given is None:
        return emit(False, f"{name}: you gave nothing (None): did you assign your answer to the variable?", quiet)
    right = {_norm_choice(expected), *(_norm_choice(a) for a in accept)}
    try:
        g = _norm_choice(given)
        hit = g in right
    except TypeError:  # an unhashable odd object
        g, hit = given, False
    if hit:
        return emit(True, f"{name}: {given!r} is right.", quiet)
    notes = {_norm_choice(k): v for k, v in (explanations or {}).items()}
    try:
        tip = notes.get(g, "") or hint
    except TypeError:
        tip = hint
    return emit(False, f"{name}: {given!r} is not the answer." + (f" Hint: {tip}" if tip else ""), quiet)


def summary(verdicts: Sequence[Verdict], quiet: bool = False) -> Verdict:
    """Combine verdicts: ok when all are ok; score = mean score."""
    n = len(verdicts)
    good = sum(bool(v) for v in verdicts)
    score = float(np.mean([v.score for v in verdicts])) if n else 0.0
    return emit(good == n, f"{good} of {n} checks pass.", quiet, score)


def isclose_number(a: float, b: float, rtol: float = 1e-6, atol: float = 0.0) -> bool:
    return math.isclose(float(a), float(b), rel_tol=rtol, abs_tol=atol)


def renderings(value: float) -> set[str]:
    """Every way a number is likely written: fixed 1-6 decimals (rounded or cut), 2-8 significant digits, scientific
    (1-6 decimals, e or E, with or without the exponent's sign and zero padding), repr.

    Renderings with fewer than two significant digits ("2", "0.02") are left out: they occur in any
    message ("1 of 3 checks") and give nothing away.
    """
    v = float(value)
    out = set()
    forms = [f"{v:.{d}f}" for d in range(1, 7)] + [f"{v:.{d}g}" for d in range(2, 9)] + [repr(v), str(v)]
    forms += [f"{math.trunc(v * 10 ** d) / 10 ** d:.{d}f}" for d in range(1, 7)]   # cut, not rounded
    for d in range(1, 7):
        s = f"{v:.{d}e}"
        mantissa, exponent = s.split("e")
        e = int(exponent)
        for ex in (exponent, str(e), f"{e:+d}", f"{e:+03d}"):
            forms += [f"{mantissa}e{ex}", f"{mantissa}E{ex}"]
    if v == int(v) and abs(v) < 1e15:
        forms.append(str(int(v)))
    else:  # "314" for 314.16 is no rendering of it: a whole number shows only a whole value
        forms = [s for s in forms if any(ch in s for ch in ".eE")]
    for s in forms:
        mantissa = s.lstrip("-").split("e")[0].split("E")[0]
        digits = mantissa.replace(".", "").lstrip("0")
        if len(digits.rstrip("0")) >= 2 or (len(digits) >= 2 and "." not in mantissa):
            out.add(s)
    return out


def _digits(s: str) -> int:
    return len(s.lstrip("-").split("e")[0].split("E")[0].replace(".", "").lstrip("0"))


_TOKEN = re.compile(r"-?\d+(?:\.\d+)*\.?(?:[eE][+\-]?\d+)?")


@functools.lru_cache(maxsize=8)
def _tokens(text: str) -> frozenset:
    """Every number written in `text`, whole: "-5.58", "6.8e+01"; not the parts of a version "4.6.7"."""
    out = set()
    for t in set(_TOKEN.findall(text)):
        mantissa, sep, exponent = _split_exp(t)
        mantissa = mantissa.rstrip(".")
        if mantissa.count(".") <= 1:
            out.add(mantissa + sep + exponent)
    return frozenset(out)


def _split_exp(t: str) -> tuple[str, str, str]:
    for sep in ("e", "E"):
        if sep in t:
            mantissa, exponent = t.split(sep, 1)
            return mantissa, sep, exponent
    return t, "", ""


@functools.lru_cache(maxsize=4096)
def _forms(v: float, min_digits: int = 0) -> frozenset:
    return frozenset(s for s in renderings(v) if _digits(s) >= min_digits)


def find_values(text: str, values: Any, *, given: Any = None, matrices: Sequence[Any] = (),
                min_digits: int = 0) -> list[str]:
    """Where `text` shows any entry of `values` in a copyable form (:func:`renderings`), or any of
    `matrices` written as a list or matrix (its entries in order, any separators, each in any
    rendering, including 0 and 1). Returns the forms found ([] when none). ``min_digits`` leaves out
    the renderings with fewer significant digits (for a large text where a short number occurs by chance).

    The student's own answer echoed back (``given``, as :func:`fmt` writes it) is not a leak. A
    number counts only where it stands on its own, whole (not inside a longer number, nor behind a
    minus sign), so "10.047", "0.0471" and the student's own "-0.047" do not show 0.047, but "0.05"
    and "4.70e-02" do (rounded, or cut, to fewer digits).
    """
    if given is not None:
        try:
            for digits in (6, 4):
                text = re.sub(r"(?<![\d.])" + re.escape(fmt(given, digits)) + r"(?![\d])", "<given>", text)
        except (TypeError, ValueError):
            pass
    tokens = _tokens(text)
    found = []
    try:
        flat = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError):
        flat = np.array([])
    for v in flat:
        if not np.isfinite(v) or v == 0:
            continue
        hit = tokens & _forms(float(v), min_digits)
        if hit:
            found.append(max(hit, key=len))
    for mat in matrices:
        entries = np.asarray(mat, dtype=float).ravel()
        alts_of = [{f"{v:g}", f"{v:.1f}", f"{v:.0f}.", repr(float(v))} | (set(renderings(v)) if v else set())
                   for v in entries]
        if not tokens & {a.rstrip(".") for a in alts_of[0]}:
            continue                          # its first entry is nowhere: no need for the slow search
        parts = ["(?:" + "|".join(re.escape(s) for s in sorted(alts, key=len, reverse=True)) + r")\d*"
                 for alts in alts_of]
        m = re.search(r"(?<![\d.\-eE])" + r"[\s,;\[\]()]+".join(parts), text)
        if m:
            found.append(m.group(0))
    return found


def leaks(message: str, expected: Any, given: Any = None) -> bool:
    """True when `message` shows any entry of `expected` in a copyable form (see :func:`find_values`)."""
    return bool(find_values(message, expected, given=given))
