"""The sensor model: the ADC and a potentiometer leg read through it."""
from __future__ import annotations

import ast
from dataclasses import dataclass


@dataclass(frozen=True)
class Formula:
    """A scalar formula, rendered as a C ``static inline`` function (the
    parameters as STEWART_ constants) and as a numpy function (the parameters
    as arguments). Every operation is parenthesized in both, so both evaluate
    in the same order and round alike. Functions: ``round`` (to nearest, ties
    to even: C nearbyint, numpy round), ``clip(x, lo, hi)`` (NaN stays NaN),
    ``pow2(n)`` (2^n as a double)."""
    name: str
    doc: str
    args: tuple[tuple[str, str], ...]        # (name, doc)
    params: tuple[tuple[str, str], ...]      # (name, STEWART_ constant)
    lets: tuple[tuple[str, str], ...]        # (name, expression)
    result: str

    def expressions(self):
        """The parsed lets and result (ast nodes)."""
        return ([(n, ast.parse(e, mode="eval").body) for n, e in self.lets],
                ast.parse(self.result, mode="eval").body)

    def evaluate(self, **values) -> float:
        """The formula at scalar ``values`` (its args and params by name), in
        the order the generated code computes it: for modelgen's own use (the
        runtimes call the generated functions)."""
        names = dict(values)
        lets, result = self.expressions()
        for name, node in lets:
            names[name] = _evaluate(node, names)
        return _evaluate(result, names)


def _evaluate(node, names: dict) -> float:
    if isinstance(node, ast.BinOp):
        a, b = _evaluate(node.left, names), _evaluate(node.right, names)
        op = type(node.op)
        if op is ast.Add:
            return a + b
        if op is ast.Sub:
            return a - b
        if op is ast.Mult:
            return a * b
        if op is ast.Div:
            return a / b
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return -_evaluate(node.operand, names)
    if isinstance(node, ast.Name):
        return names[node.id]
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Call):
        fn = node.func.id
        args = [_evaluate(a, names) for a in node.args]
        if fn == "round":                           # ties to even, as C's nearbyint
            x = args[0]
            return x if x != x or abs(x) == float("inf") else float(round(x))
        if fn == "clip":
            x, lo, hi = args
            return lo if x < lo else (hi if x > hi else x)
        if fn == "pow2":
            return 2.0 ** args[0]
        other = next(f for f in SENSOR_MODELS if f.name == fn)
        return other.evaluate(**{p: names[p] for p, _ in other.params},
                              **{a: v for (a, _), v in zip(other.args, args)})
    raise ValueError(f"a formula may not hold {ast.dump(node)}")


def sensor_model(name: str) -> Formula:
    return next(f for f in SENSOR_MODELS if f.name == name)


_ADC_PARAMS = (("adc_min", "ADC_MIN"), ("adc_max", "ADC_MAX"), ("adc_bits", "ADC_BITS"))

SENSOR_MODELS = (
    Formula("adc_lsb", "The ADC's step (V per count): adc_bits codes over [adc_min, adc_max).",
            (), _ADC_PARAMS, (), "(adc_max - adc_min) / pow2(adc_bits)"),
    Formula("adc_volts",
            "The ADC's reading (V) of a voltage: adc_bits codes over [adc_min, adc_max), "
            "rounded to the nearest code (ties to even), clipped at the rails.",
            (("volts", "V at the input"),), _ADC_PARAMS,
            (("lsb", "adc_lsb()"),
             ("code", "clip(round((volts - adc_min) / lsb), 0, pow2(adc_bits) - 1)")),
            "adc_min + code * lsb"),
    Formula("potentiometer_length",
            "A leg length (m) as the board reads it: the wiper voltage offset + gain s_true "
            "plus noise_volts, through the ADC (adc_volts), back to metres with the same "
            "calibration.",
            (("s_true", "m, the leg's length"), ("noise_volts", "V, the wiper's noise")),
            (("gain", "POT_GAIN"), ("offset", "POT_OFFSET")) + _ADC_PARAMS,
            (("v", "offset + gain * s_true + noise_volts"),),
            "(adc_volts(v) - offset) / gain"),
)
