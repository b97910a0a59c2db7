"""Settings shared by both Python models.

The moment fits of bssrdf-model.md section 3 are given for "eta < 1" and "eta > 1"; which one applies at
exactly 1 is not specified, and there the two fits of each moment differ (2C1: 0.000207 vs 0.004333,
3C2: -0.000338 vs -0.006840), which changes the directional dipole by up to tens of percent at eta = 1.
The rule is selectable here (environment variable SSSFIT_XC_ETA1_BRANCH, or set_eta1_rule()):

  reference  (default) as the authors' reference program: 2C1 takes the "eta > 1" fit only for x > 1
             (so the "eta < 1" fit at 1); its 3C2 has only the "eta > 1" fit, used for x >= 1
  high       both moments take the "eta > 1" fit for x >= 1
  low        both moments take the "eta < 1" fit for x <= 1 (closest to the exact 0 at eta = 1)
"""

import os

ETA1_RULES = {  # name: (2C1 uses its "eta > 1" fit at x == 1, 3C2 uses its "eta > 1" fit at x == 1)
    "reference": (False, True),
    "high": (True, True),
    "low": (False, False),
}

_rule = os.environ.get("SSSFIT_XC_ETA1_BRANCH", "reference")
if _rule not in ETA1_RULES:
    raise ValueError(f"SSSFIT_XC_ETA1_BRANCH={_rule!r}: expected one of {sorted(ETA1_RULES)}")
_listeners = []


def eta1_rule():
    return _rule


def c1_high_at_one():
    return ETA1_RULES[_rule][0]


def c2_high_at_one():
    return ETA1_RULES[_rule][1]


def set_eta1_rule(name):
    """Select the branch rule at eta == 1 for both models (clears the compiled JAX functions)."""
    global _rule
    if name not in ETA1_RULES:
        raise ValueError(f"eta1 rule {name!r}: expected one of {sorted(ETA1_RULES)}")
    _rule = name
    for f in _listeners:
        f()


def on_change(f):
    _listeners.append(f)
