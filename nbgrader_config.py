"""nbgrader configuration of the course kit (read by every `nbgrader` command run from this folder).

Graded notebooks are written once in solutions/<assignment>/ (the instructor version, with model
answers and hidden tests); `nbgrader generate_assignment <assignment> --force` writes the student
version to exercises/<assignment>/. Grading: see "For instructors: grading" in README.md.
"""
import os

c = get_config()  # noqa: F821 (provided by nbgrader)

c.CourseDirectory.root = os.path.dirname(os.path.abspath(__file__))
c.CourseDirectory.course_id = "estimation-for-navigation"
c.CourseDirectory.source_directory = "solutions"
c.CourseDirectory.release_directory = "exercises"
# submitted/<student>/<assignment>/, autograded/..., feedback/... and gradebook.db stay at the root
# (ignored by git).

# Every cell of an assignment runs in well under a second: 30 s stops a student's infinite loop and
# grades the rest of the notebook.
c.Execute.timeout = 30
c.Execute.interrupt_on_timeout = True

# A locked test cell that a student deleted is put back from the gradebook (edited ones always are).
c.OverwriteCells.add_missing_cells = True

# The student version keeps the answer variables (set to ... before the solution region), so an
# unanswered part gives a check message, not a NameError.
c.ClearSolutions.code_stub = {"python": "# YOUR CODE HERE"}
c.ClearSolutions.text_stub = "YOUR ANSWER HERE"

# The answer key and partial-credit policy (solutions/<assignment>/key.py) never reach the release.
c.CourseDirectory.ignore = [".ipynb_checkpoints", "*.pyc", "__pycache__", "feedback", "key.py"]
