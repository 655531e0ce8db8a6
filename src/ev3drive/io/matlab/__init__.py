"""The lab's MATLAB scripts, read and never executed: a bounded evaluator of what they hold.

A lab script (``Robot_model_param.m`` and its later versions) sets the lab's parameters in its
first lines and then often goes on to plot, loop and call Simulink. :func:`read_matlab_script`
evaluates what such a script holds and skips the rest with a note each:

* assignments of numbers, row and column vectors and matrices (``initcond = [0; -0.05; 0; 0]``,
  ``K = [1 2; 3 4]``, ``t = 0:Ts:10``), with ``+ - * / \\ ^`` and their element-wise forms,
  transposes, indexing (``K(2)``), ``pi``, ``eps`` and the functions of :data:`FUNCTIONS`
  (``sqrt``, ``exp``, ``sind``, ``cosd``, ...);
* the transfer-function idioms ``tf([...], [...])``, ``s = tf('s'); C = (Tm0*s+1)/...``,
  ``c2d(C, Ts, 'tustin')`` and ``[num, den] = tfdata(Cd, 'v')``: they are evaluated and compared
  with the open-loop controller ev3drive builds itself from Km0, Tm0, To and Ts;
* plotting (``figure``, ``plot``, ``hold on``, ...), Simulink commands, other function calls,
  ``for``/``while``/``if``/``switch``/``try`` blocks and local functions are skipped with a note
  naming ``file:line``; ``clear``, ``clc``, ``close`` and ``format`` are skipped silently.

A script is refused (:class:`~ev3drive.errors.ParameterError` naming ``file:line``) only when a
value the run needs, one of the lab's names (:data:`~ev3drive.model.params.LAB_ALIASES`), is
malformed, cannot be evaluated, or is set only inside a skipped block.

The evaluator is bounded, so no file can make it crash or run long: an expression has at most
:data:`MAX_EXPR_CHARS` characters and :data:`MAX_DEPTH` levels of nesting, a value at most
:data:`MAX_ELEMENTS` elements, a transfer function at most order :data:`MAX_ORDER`; a result that
overflows a float (``10^400``, ``exp(1000)``) or is complex (``sqrt(-1)``, ``(-8)^(1/3)``,
``2i``) is refused. ``^`` is left-associative as in MATLAB (``9^9^9`` is ``(9^9)^9``).

The package, one concept per module (this one re-exports the public names):

* :mod:`~ev3drive.io.matlab.values`: the values an expression computes, the bounds, the errors;
* :mod:`~ev3drive.io.matlab.lexer`: text into tokens;
* :mod:`~ev3drive.io.matlab.arithmetic`: the operators on numbers and matrices;
* :mod:`~ev3drive.io.matlab.tfalgebra`: transfer functions (``tf``, ``c2d``, ``tfdata``, ...);
* :mod:`~ev3drive.io.matlab.functions`: the function library :data:`FUNCTIONS`;
* :mod:`~ev3drive.io.matlab.evaluator`: the parser that evaluates as it parses, :func:`evaluate`;
* :mod:`~ev3drive.io.matlab.script`: a whole script, :func:`read_matlab_script`.
"""

from __future__ import annotations

from ev3drive.io.matlab.evaluator import evaluate, safe_eval
from ev3drive.io.matlab.functions import FUNCTIONS
from ev3drive.io.matlab.script import MatlabScript, read_matlab_script
from ev3drive.io.matlab.values import (
    MAX_DEPTH,
    MAX_ELEMENTS,
    MAX_EXPR_CHARS,
    MAX_ORDER,
    ExpressionError,
    TransferFunction,
    UnknownNameError,
    UnsupportedCallError,
)

__all__ = [
    "ExpressionError",
    "UnknownNameError",
    "UnsupportedCallError",
    "TransferFunction",
    "MatlabScript",
    "FUNCTIONS",
    "MAX_EXPR_CHARS",
    "MAX_DEPTH",
    "MAX_ELEMENTS",
    "MAX_ORDER",
    "evaluate",
    "safe_eval",
    "read_matlab_script",
]
