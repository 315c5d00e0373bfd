"""Your turn: the exercises of the lecture notebooks (side wing; see :mod:`course_lib.yourturn.core`).

    from course_lib import yourturn
    my_dx = ...                                   # replace the ... with your answer
    yourturn.check("05.gn_step", my_dx, problem=problem, x=x0)
    yourturn.hint("05.gn_step")                   # the second hint: the formula with a gap

``check`` says right, not answered yet (with the first hint: the idea), or what kind of wrong an
answer is; ``hint`` gives the next rung of the ladder; ``example`` a context to try an exercise on;
``case`` the arguments of a failing test case of a "write a function" exercise. None of them
gives the expected value.
"""
from .core import Exercise, case, check, example, get, hint

__all__ = ["Exercise", "case", "check", "example", "get", "hint"]
