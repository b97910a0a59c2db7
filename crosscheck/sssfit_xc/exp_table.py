"""Reference values of exp(x) at 80 significant digits (mpmath), for the test of the lanes' polynomial exp.

    python -m sssfit_xc.exp_table [--out ../tests/data/exp_mpmath.txt] [--seed 13]

Writes one line per argument: the argument as the 16 hex digits of its f64 bits, the correctly rounded
f64 value of exp(x) as hex bits, and the offset of the exact value from that f64 in units in the last
place of it (between -0.5 and 0.5; `exact = rounded + offset * ulp`). The arguments cover the range the
models use (x <= 0: exp(-sigma_tr r)) and the rest of the f64 range of exp:

* special points: +-0, the smallest subnormal, tiny magnitudes, the subnormal threshold (-708.4), the
  underflow threshold (-745.13), the overflow threshold (709.78);
* the reduction's boundaries: x near (k + 1/2) ln 2 for k from -1075 to 1023, where the nearest
  integer to x / ln 2 changes and |r| is largest;
* integers from -745 to 709;
* seeded uniform points in [-746, 0] and in [0, 710], and seeded log-uniform magnitudes from 1e-20 to
  745 of both signs.

The correctly rounded value is found by Python's float() of an 60-digit decimal string (correctly
rounded, subnormals included), not by mpmath's own conversion (which can round twice for subnormals).
"""

from __future__ import annotations

import argparse
import os
import random
import struct

import mpmath

mpmath.mp.dps = 80


def bits(x: float) -> str:
    return format(struct.unpack("<Q", struct.pack("<d", x))[0], "016x")


def ulp(x: float) -> float:
    """The spacing of f64 at |x| (the next float above |x| minus |x|); 2^-1074 for subnormals and 0."""
    x = abs(x)
    if x == 0.0:
        return 5e-324
    b = struct.unpack("<Q", struct.pack("<d", x))[0]
    return struct.unpack("<d", struct.pack("<Q", b + 1))[0] - x


def arguments(seed: int) -> list[float]:
    rng = random.Random(seed)
    xs = [0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, 1e-17, -1e-17, 1e-8, -1e-8, 0.5, -0.5, 1.0, -1.0,
          -708.3964185322641, -708.39641853226, -708.4, -709.0, -744.4400719213812, -745.1332191019411,
          -745.1332191019412, -745.0, -745.5, -746.0, 709.782712893384, 709.78, 700.0]
    ln2 = mpmath.log(2)
    for k in range(-1075, 1024, 7):
        mid = float((k + mpmath.mpf(1) / 2) * ln2)
        for eps in (0.0, 1e-12, -1e-12, 1e-15):
            xs.append(mid + eps * max(1.0, abs(mid)))
    xs += [float(k) for k in range(-745, 710, 3)]
    xs += [rng.uniform(-746.0, 0.0) for _ in range(400)]
    xs += [rng.uniform(0.0, 710.0) for _ in range(100)]
    for _ in range(200):
        m = 10.0 ** rng.uniform(-20.0, 2.872)
        xs.append(-m if rng.random() < 0.75 else m)
    out, seen = [], set()
    for x in xs:
        if -746.0 <= x <= 710.0 and bits(x) not in seen:
            seen.add(bits(x))
            out.append(x)
    return out


def row(x: float) -> str:
    exact = mpmath.exp(mpmath.mpf(x))
    rounded = float(mpmath.nstr(exact, 60, min_fixed=1, max_fixed=0)) if exact < 1e309 else float("inf")
    if rounded == float("inf"):
        offset = 0.0
    else:
        offset = float((exact - mpmath.mpf(rounded)) / mpmath.mpf(ulp(rounded)))
    assert abs(offset) <= 0.5 + 1e-12, (x, offset)
    return f"{bits(x)} {bits(rounded)} {offset:+.6f}"


def main(argv=None):
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(here, "..", "..", "tests", "data", "exp_mpmath.txt"))
    ap.add_argument("--seed", type=int, default=13)
    a = ap.parse_args(argv)
    xs = arguments(a.seed)
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as f:
        f.write(f"# exp(x) at 80 digits (mpmath {mpmath.__version__}), written by "
                f"crosscheck/sssfit_xc/exp_table.py --seed {a.seed}\n")
        f.write("# x (f64 bits, hex)  exp(x) correctly rounded (f64 bits, hex)  (exact - rounded) / ulp\n")
        for x in xs:
            f.write(row(x) + "\n")
    print(f"exp_table: {len(xs)} arguments -> {a.out}")


if __name__ == "__main__":
    main()
