"""The "Your turn" exercises of the lecture notebooks: a registry of exercises and their checks.

An exercise is a task the student has to do (derive a Jacobian entry, take one Gauss-Newton step
by hand, fill in the Kalman gain ...). In the notebook the answer starts as ``...``::

    my_dx = ...                                        # your turn
    yourturn.check("05.gn_step", my_dx, problem=problem, x=x0)

and the check answers "not answered yet" with the first rung of the hint ladder: the idea, the
quantities involved and where the notebook derived them, never the formula. ``yourturn.hint(key)``
gives the second rung (the formula with a gap to fill); a wrong answer gets a hint that names its
mistake (the sign, a unit, a missing term), never the right value.

What a student can reach is :class:`Exercise`: its key, title and kind, ``check``, ``hint`` and
``example`` (a context the exercise can be tried on). How the model answer is computed, the likely
mistakes and their hints stay in this module's private registry: no public call, attribute or
docstring returns the expected value. ``tests/test_yourturn.py`` runs every model answer (✓), the
placeholder ("not answered yet") and at least five wrong answers per exercise, and checks that no
message shows the expected value.

Exercises are registered one file per notebook, ``course_lib/yourturn/nNN.py``, with the three
builders :func:`numeric`, :func:`choice` and :func:`function`.
"""
from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import checks


@dataclass(frozen=True)
class _Spec:
    """How one exercise is judged (private: it can compute the expected value).

    - ``solve(**context)``: the model answer (a value, a choice, or a reference function);
    - ``judge(given, expected, context, quiet)``: the Verdict for a given answer;
    - ``mistakes(expected, **context)``: [(wrong answer, hint)], the likely mistakes (at least three);
    - ``secret(expected, **context)``: the values no message may show (default: the expected value);
    - ``cases(**context)``: the argument tuples of a "write a function" exercise.
    """

    key: str
    title: str
    kind: str
    solve: Callable[..., Any]
    judge: Callable[..., checks.Verdict]
    mistakes: Callable[..., list]
    example: Callable[[], dict]
    idea: str
    gap: str
    secret: Callable[..., Any] | None = None
    accept: tuple = ()
    cases: Callable[..., list] | None = None


_SPECS: dict[str, _Spec] = {}


class Exercise:
    """One "Your turn" exercise: ``check(answer, **context)``, ``hint()`` and ``example()``.

    ``key`` is "NN.name" (NN the notebook), ``kind`` is "numeric", "choice" or "function".
    """

    __slots__ = ("key", "title", "kind")

    def __init__(self, key: str, title: str, kind: str):
        object.__setattr__(self, "key", key)
        object.__setattr__(self, "title", title)
        object.__setattr__(self, "kind", kind)

    def __setattr__(self, name, value):
        raise AttributeError("an exercise cannot be changed")

    def __repr__(self) -> str:
        return f"<exercise {self.key}: {self.title} ({self.kind})>"

    def __dir__(self):
        return ["check", "example", "hint", "key", "kind", "notebook", "title"]

    @property
    def notebook(self) -> str:
        """The notebook's number, "05" for "05.gn_step"."""
        return self.key.split(".", 1)[0]

    def check(self, given: Any, *, quiet: bool = False, **context) -> checks.Verdict:
        """Check an answer: prints one message (right, not answered yet, or what kind of wrong) and
        returns the Verdict. The context is what the notebook's exercise cell passes."""
        return _check(_SPECS[self.key], given, quiet, context)

    def hint(self, level: int = 2, *, quiet: bool = False) -> str:
        """The hint ladder: level 1 is the idea (what the check says while unanswered), level 2
        the formula with a gap. Prints it (unless quiet) and returns it."""
        text = _hint_text(_SPECS[self.key], level)
        if not quiet:
            print(text)
        return text

    def example(self) -> dict:
        """A context this exercise can be checked with outside its notebook (for trying it out)."""
        return dict(_SPECS[self.key].example())


def _hint_text(spec: _Spec, level: int) -> str:
    if level not in (1, 2):
        raise ValueError(f"hint level must be 1 (the idea) or 2 (a formula with a gap), got {level!r}")
    return f"{spec.title}, hint {level} of 2: {spec.idea if level == 1 else spec.gap}"


def _more(spec: _Spec) -> str:
    return f' More: yourturn.hint("{spec.key}").'


def _check(spec: _Spec, given: Any, quiet: bool, context: dict) -> checks.Verdict:
    if given is Ellipsis:
        return checks.not_answered(spec.title, spec.idea + _more(spec), quiet)
    try:
        expected = spec.solve(**context)
    except TypeError as exc:  # the notebook passed the wrong context: a maintainer's mistake
        raise TypeError(f"yourturn.check({spec.key!r}): the context {sorted(context)} does not fit "
                        f"this exercise ({exc})") from exc
    v = spec.judge(given, expected, context, True)
    if not v.ok and v.answered and "Hint:" not in v.message:
        v.message += f" Hint: {spec.gap}"          # nothing more specific fits: the second rung
    if not quiet:
        print(v.message)
    return v


def _expected(key: str, **context) -> Any:
    """The model answer of exercise `key` (for the tests and the solutions: never shown to students)."""
    return _SPECS[key].solve(**context)


def _secret(key: str, **context) -> Any:
    """The values no message of exercise `key` may show."""
    spec = _SPECS[key]
    expected = spec.solve(**context)
    return expected if spec.secret is None else spec.secret(expected, **context)


def _register(spec: _Spec) -> Exercise:
    if "." not in spec.key or not spec.key.split(".", 1)[0].isdigit():
        raise ValueError(f"exercise key {spec.key!r} must be 'NN.name' with NN the notebook number")
    if spec.key in _SPECS:
        raise ValueError(f"exercise {spec.key!r} is registered twice")
    if not spec.idea or not spec.gap:
        raise ValueError(f"exercise {spec.key!r} needs both rungs of the hint ladder (idea and gap)")
    _SPECS[spec.key] = spec
    return Exercise(spec.key, spec.title, spec.kind)


def _unregister(key: str) -> None:
    _SPECS.pop(key, None)


def numeric(key: str, title: str, *, solve: Callable[..., Any], idea: str, gap: str,
            mistakes: Callable[..., list], example: Callable[[], dict] = dict, unit: str = "",
            rtol: float = 1e-6, atol: float = 0.0, halves: bool = False) -> Exercise:
    """A number, vector or matrix answer, judged by :func:`course_lib.checks.check_value`.

    ``mistakes(expected, **context)`` returns [(wrong value or predicate, hint), ...]. ``halves``:
    a 1/2 or a 2 is a likely slip here (an integral, a Gaussian's exponent), so a factor of 2 gets
    the generic hint; elsewhere it does not.
    """
    def judge(given, expected, context, quiet):
        wrong = _safe_mistakes(mistakes, expected, context)
        return checks.check_value(title, given, expected, unit=unit, rtol=rtol, atol=atol, mistakes=wrong,
                                  halves=halves, quiet=quiet)

    return _register(_Spec(key, title, "numeric", solve, judge, mistakes, example, idea, gap))


def choice(key: str, title: str, *, answer: Any, idea: str, gap: str, explanations: dict,
           accept: tuple = (), example: Callable[[], dict] = dict) -> Exercise:
    """A one-word or multiple-choice answer; ``explanations`` maps likely wrong choices to hints
    (they are the exercise's mistakes); ``accept`` lists synonyms that are right too."""
    def judge(given, expected, context, quiet):
        return checks.check_choice(title, given, expected, accept=accept, explanations=explanations, quiet=quiet)

    def wrong(expected, **context):
        return list(explanations.items())

    return _register(_Spec(key, title, "choice", lambda **ctx: answer, judge, wrong, example, idea, gap,
                           secret=lambda expected, **ctx: None, accept=tuple(accept)))


def function(key: str, title: str, *, reference: Callable, cases: Callable[..., list], idea: str, gap: str,
             mistakes: list, forbidden: tuple = (), example: Callable[[], dict] = dict, unit: str = "",
             rtol: float = 1e-6, atol: float = 0.0) -> Exercise:
    """A function the student writes; ``cases(**context)`` gives argument tuples, the reference
    function the expected outputs; ``mistakes`` = [(wrong function, hint), ...]; ``forbidden``
    lists the library functions the exercise asks to write (handing them in, or a function that
    calls them, is refused and said so)."""
    def judge(given, expected_fn, context, quiet):
        args_list = cases(**context)
        table = [(args, expected_fn(*args)) for args in args_list]
        return checks.check_function(title, given, table, unit=unit, rtol=rtol, atol=atol, mistakes=mistakes,
                                     forbidden=forbidden, case_help=f'yourturn.case("{key}", i)', quiet=quiet)

    def secret(expected_fn, **context):
        outs = [np.asarray(expected_fn(*args), dtype=float).ravel() for args in cases(**context)]
        return np.concatenate(outs) if outs else np.array([])

    return _register(_Spec(key, title, "function", lambda **ctx: reference, judge,
                           lambda expected, **ctx: list(mistakes), example, idea, gap, secret=secret, cases=cases))


def _safe_mistakes(mistakes, expected, context) -> list:
    try:
        return list(mistakes(expected, **context))
    except Exception:  # a student's odd context must never crash the check
        return []


def load_all() -> dict[str, Exercise]:
    """Every exercise of every notebook, key -> Exercise (imports each ``nNN`` module of this package)."""
    for m in pkgutil.iter_modules([str(Path(__file__).parent)]):
        if m.name.startswith("n") and m.name[1:].isdigit():
            importlib.import_module(f"{__package__}.{m.name}")
    return {k: Exercise(s.key, s.title, s.kind) for k, s in sorted(_SPECS.items())}


def get(key: str) -> Exercise:
    """The exercise registered under `key` (loading the notebook's file on first use)."""
    if key not in _SPECS:
        number = key.split(".", 1)[0]
        try:
            importlib.import_module(f"{__package__}.n{number}")
        except ModuleNotFoundError:
            pass
    if key not in _SPECS:
        raise KeyError(f"no exercise {key!r}; the exercises of notebook {key.split('.', 1)[0]} are "
                       f"{sorted(k for k in load_all() if k.startswith(key.split('.', 1)[0] + '.'))}")
    s = _SPECS[key]
    return Exercise(s.key, s.title, s.kind)


def check(key: str, given: Any, *, quiet: bool = False, **context) -> checks.Verdict:
    """Check the student's answer to exercise `key`; prints one message and returns the Verdict.

    ``...`` (the placeholder) gives "not answered yet" with the first hint (the idea); a wrong
    answer gives what kind of wrong it is, never the expected value.
    """
    return get(key).check(given, quiet=quiet, **context)


def hint(key: str, level: int = 2, *, quiet: bool = False) -> str:
    """The next rung of exercise `key`'s hint ladder (level 2: the formula with a gap); prints it."""
    return get(key).hint(level, quiet=quiet)


def example(key: str) -> dict:
    """A context exercise `key` can be checked with (the notebook passes its own)."""
    return get(key).example()


def case(key: str, i: int, **context) -> tuple:
    """The arguments of test case `i` (counting from 0) of a "write a function" exercise, in full
    precision, to call your function on when the check reports that case failing."""
    spec = _SPECS[get(key).key]
    if spec.cases is None:
        raise ValueError(f"exercise {key!r} is not a 'write a function' exercise: it has no test cases")
    all_cases = spec.cases(**context)
    if not 0 <= int(i) < len(all_cases):
        raise IndexError(f"exercise {key!r} has test cases 0 to {len(all_cases) - 1}, not {i!r}")
    return tuple(all_cases[int(i)])
