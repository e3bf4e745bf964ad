"""The independent numpy oracle: the project's pre-kernel implementation, kept for tests.

These modules are the numpy code that ``swarm_env`` ran before the compiled kernel
(``swarm_env/kernel.py``) replaced it: ``dynamics`` (eq. 26 and RK4, also the textbook
RK4), ``sensing`` (dense all-pairs and KD-tree paths), ``controllers`` (DPD and PD) and
:func:`simulate`, the control period composed from them in the paper's order. They share
nothing with the kernel but the parameter dataclasses, so a test that compares the two
compares two implementations of the same equations. Sums over neighbours run in index
order (``_seq_sum``), as the kernel's do, so that equal inputs give equal bits wherever
the arithmetic is the same.
"""

from .simulate import oracle_simulate

__all__ = ["oracle_simulate"]
