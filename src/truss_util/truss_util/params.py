"""One way to declare a node's parameters: a typed default, a description, a range, a read-only
flag and (for strings) the allowed values, turned into a ``ParameterDescriptor``.

Every node lists its parameters as ``{name: Param(...)}`` and calls :func:`declare_parameters`,
which returns the values. A value that does not fit (outside the range, of the wrong type, not
one of the choices) raises :class:`ParameterError` naming the parameter, which the node ``main``
wrapper (:func:`truss_util.node_main.run_node`) prints as one line before exiting with status 2.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any
from collections.abc import Mapping

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter

__all__ = ['Param', 'ParameterError', 'descriptor', 'declare_parameters']

_TYPE_WORDS = {
    Parameter.Type.BOOL: 'a bool', Parameter.Type.INTEGER: 'an integer',
    Parameter.Type.DOUBLE: 'a double', Parameter.Type.STRING: 'a string',
    Parameter.Type.BYTE_ARRAY: 'a byte array', Parameter.Type.BOOL_ARRAY: 'a bool array',
    Parameter.Type.INTEGER_ARRAY: 'an integer array', Parameter.Type.DOUBLE_ARRAY: 'a double array',
    Parameter.Type.STRING_ARRAY: 'a string array', Parameter.Type.NOT_SET: 'not set',
}


class ParameterError(ValueError):
    """A parameter value the node cannot start with; the message starts ``parameter <name>:``."""

    def __init__(self, name: str, why: str) -> None:
        super().__init__(f'parameter {name}: {why}')
        self.name = name


@dataclass(frozen=True)
class Param:
    """One parameter of a node.

    Attributes
    ----------
    default : value or rclpy.parameter.Parameter.Type
        The default (its type is the parameter's type: write ``1.0`` for a double), or a
        ``Parameter.Type`` for a parameter without a default (for example an empty
        ``DOUBLE_ARRAY``).
    description : str
    range : (low, high), optional
        Inclusive range of a double or integer parameter (checked by rcl).
    read_only : bool
        Cannot be changed after start-up.
    choices : tuple of str, optional
        The allowed values of a string parameter.
    """

    default: Any
    description: str
    range: tuple[float, float] | None = None
    read_only: bool = False
    choices: tuple[str, ...] | None = None


def descriptor(p: Param) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of ``p`` (range as a floating-point or integer range)."""
    text = p.description
    if p.choices:
        text += ' (one of ' + ', '.join(repr(c) for c in p.choices) + ')'
    d = ParameterDescriptor(description=text, read_only=p.read_only)
    if p.range is not None:
        lo, hi = p.range
        if isinstance(p.default, int) and not isinstance(p.default, bool):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def _given(node, name: str) -> Any:
    """The value given for ``name`` on the command line or in a parameter file (or None)."""
    over = getattr(node, '_parameter_overrides', {}).get(name)
    return None if over is None else over.value


def _type_word(value: Any) -> str:
    try:
        return _TYPE_WORDS[Parameter.Type.from_parameter_value(value)]
    except (TypeError, KeyError):
        return type(value).__name__


def declare_parameters(node, spec: Mapping[str, Param]) -> dict[str, Any]:
    """Declare every parameter of ``spec`` on ``node``; return name -> value.

    Raises
    ------
    ParameterError
        A value outside its range, of another type than the default, or not one of the choices
        (the message names the parameter, the value and what was expected).
    """
    out: dict[str, Any] = {}
    for name, p in spec.items():
        try:
            node.declare_parameter(name, p.default, descriptor(p))
        except InvalidParameterValueException:
            lo, hi = p.range if p.range is not None else (None, None)
            raise ParameterError(name, f'{_given(node, name)!r} is outside the range '
                                       f'[{lo}, {hi}]') from None
        except InvalidParameterTypeException:
            value = _given(node, name)
            want = (_TYPE_WORDS[p.default] if isinstance(p.default, Parameter.Type)
                    else _type_word(p.default))
            raise ParameterError(name, f'expected {want}, got {value!r} '
                                       f'({_type_word(value)})') from None
        value = node.get_parameter_or(name, Parameter(name, value=None)).value   # None: no default
        if p.choices is not None and value not in p.choices:
            raise ParameterError(name, 'expected one of ' + ', '.join(repr(c) for c in p.choices)
                                 + f', got {value!r}')
        out[name] = value
    return out
