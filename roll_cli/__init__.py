"""roll: RoLL, the Robot Learning Language, in Python.

Experience automata watch an instrumented plan interpreter that drives a pybullet
kitchen, record context-specific experience into a SQL store, and feed learners whose
functions the plans call at once.
"""

__version__ = "0.1.0"
