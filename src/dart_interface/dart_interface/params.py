"""Node parameters as one table: declared, described, range-checked and listed by `--help`.

    PARAMS = (
        ParamSpec("mode", "none", "noise model", choices=("none", "gaussian")),
        ParamSpec("beta", 0.5, "DAgger mixing", low=0.0, high=1.0),
        ParamSpec("sessions", Parameter.Type.STRING_ARRAY, "session directories"),
    )
    values = declare_parameters(node, PARAMS)   # ValueError names the field and what fits

A parameter given on the command line that the table does not know (`width:=0` for
`image_width`) is refused with the known names, not ignored. Choices are checked at start and
on every later change; ranges are rclpy's (they hold for `ros2 param set` too); a read-only
parameter cannot change after start. rclpy checks a changed value's type before any of the
node's callbacks and answers "Wrong parameter type, expected 'Type.INTEGER' got 'Type.DOUBLE'"
without saying which parameter; declare_parameters makes that reason start with the name
(`seed: Wrong parameter type, ...; got 1.5`), so `ros2 param set` and SetParameters callers
are told which field was refused.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.parameter import Parameter

__all__ = ["ParamSpec", "declare_parameters", "help_text"]

# Parameters every rclpy node has, whoever declares them.
BUILTIN = frozenset({"use_sim_time", "start_type_description_service"})


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any  # a value, or a Parameter.Type for a parameter without a default
    description: str
    low: float | None = None  # inclusive range, for numbers
    high: float | None = None
    choices: tuple[str, ...] | None = None  # for strings
    read_only: bool = False  # fixed once the node runs

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(name=self.name, description=self.description,
                                read_only=self.read_only)  # fmt: skip
        if self.choices:
            d.additional_constraints = f"one of: {', '.join(self.choices)}"
        if self.low is not None:
            if isinstance(self.default, int) and not isinstance(self.default, bool):
                d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high),
                                                step=1)]  # fmt: skip
            else:
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(self.low), to_value=float(self.high))
                ]
        return d

    def check(self, value) -> str | None:
        """Why `value` does not fit (None when it does): choices only; rclpy checks the rest."""
        if self.choices and value not in self.choices:
            return f"{self.name} must be one of {list(self.choices)}; got {value!r}"
        return None

    def help_line(self) -> str:
        default = "(none)" if isinstance(self.default, Parameter.Type) else repr(self.default)
        extra = []
        if self.choices:
            extra.append(f"one of {', '.join(self.choices)}")
        if self.low is not None:
            extra.append(f"in [{self.low}, {self.high}]")
        if self.read_only:
            extra.append("fixed at start")
        tail = f" ({'; '.join(extra)})" if extra else ""
        return f"  {self.name:<22} {default:<14} {self.description}{tail}"


def declare_parameters(node, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """Declare `specs` on `node`; return their values. ValueError for unknown or unfit ones."""
    known = {s.name for s in specs}
    unknown = sorted(set(node._parameter_overrides) - known - BUILTIN)
    if unknown:
        raise ValueError(
            f"unknown parameter{'s' if len(unknown) > 1 else ''} {unknown} for "
            f"{node.get_name()}; known: {sorted(known)}"
        )
    values = {}
    for spec in specs:
        values[spec.name] = node.declare_parameter(spec.name, spec.default, spec.descriptor()).value
        if (reason := spec.check(values[spec.name])) is not None:
            raise ValueError(reason)
    by_name = {s.name: s for s in specs}

    def validate(params) -> SetParametersResult:
        for param in params:
            spec = by_name.get(param.name)
            reason = spec.check(param.value) if spec else None
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(validate)
    _name_type_errors(node)
    return {k: ([] if v is None else v) for k, v in values.items()}


def _name_type_errors(node) -> None:
    """Prefix rclpy's nameless type refusals with the parameter's name (see the docstring)."""
    apply = node._apply_descriptor  # rclpy's per-parameter check, used by every set path

    def apply_named(parameter, descriptor=None, check_read_only=True):
        result = apply(parameter, descriptor, check_read_only)
        if not result.successful and result.reason.startswith("Wrong parameter type"):
            result.reason = f"{parameter.name}: {result.reason}; got {parameter.value!r}"
        return result

    node._apply_descriptor = apply_named


def help_text(specs: Sequence[ParamSpec]) -> str:
    lines = ["parameters (--ros-args -p NAME:=VALUE):", *(s.help_line() for s in specs)]
    return "\n".join(lines)
