#!/usr/bin/env python3
"""The peer a user might write instead of armcal: the same least-squares
calibration of reference points (standard DH, seed eq. 1-2) with numpy and
scipy.optimize.least_squares (Levenberg-Marquardt, finite-difference
Jacobian), the parameters armcal holds held, standard errors from the
Jacobian at the solution. scripts/bench.sh times it as a whole process,
interpreter start included, against armcal_calibrate on the same files.

  python3 bench/peer_scipy.py --model=config/gao2016_nominal.yaml \\
      --poses=datasets/gao2016_sim/ident_50.csv --fix=theta6,alpha6

Prints the estimates (deg, mm) with their standard errors. Needs
python3-numpy, python3-scipy and python3-yaml (Debian packages).
"""
import argparse
import csv
import sys

import numpy as np
import yaml
from scipy.optimize import least_squares

KINDS = ("theta", "d", "a", "alpha")


def load_model(path):
    with open(path) as f:
        doc = yaml.safe_load(f)
    links = np.array([[link["theta"], link["d"], link["a"], link["alpha"]]
                      for link in doc["links"]], dtype=float)
    probe = doc.get("probe", {})
    return links, float(probe.get("l", 0.0)), float(probe.get("x", 0.0)), float(probe.get("y", 0.0))


def load_poses(path, n):
    with open(path) as f:
        rows = [r for r in csv.reader(line for line in f if not line.startswith("#") and line.strip())]
    header = rows[0]
    q = np.radians(np.array([[float(r[header.index(f"q{j + 1}")]) for j in range(n)] for r in rows[1:]]))
    x = np.array([[float(r[header.index(c)]) for c in "xyz"] for r in rows[1:]])
    return q, x


def probe_positions(params, q, px, py):
    """Probe tips (m × 3) for parameters [theta, d, a, alpha per link (rad, mm), l]."""
    n = q.shape[1]
    links = params[:4 * n].reshape(n, 4)
    x = np.full(q.shape[0], px)
    y = np.full(q.shape[0], py)
    z = np.full(q.shape[0], params[4 * n])
    for i in range(n - 1, -1, -1):  # from the probe back: Rz(q+θ)·((a, 0, d) + Rx(α)·p)
        theta, d, a, alpha = links[i]
        ca, sa = np.cos(alpha), np.sin(alpha)
        x1, y1, z1 = x + a, ca * y - sa * z, sa * y + ca * z + d
        phi = q[:, i] + theta
        cp, sp = np.cos(phi), np.sin(phi)
        x, y, z = cp * x1 - sp * y1, sp * x1 + cp * y1, z1
    return np.stack([x, y, z], axis=1)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--poses", required=True)
    parser.add_argument("--fix", default="theta6,alpha6", help="parameters held at the nominal")
    args = parser.parse_args()
    links, l, px, py = load_model(args.model)
    n = links.shape[0]
    q, measured = load_poses(args.poses, n)
    nominal = np.concatenate([np.column_stack([np.radians(links[:, 0]), links[:, 1], links[:, 2],
                                               np.radians(links[:, 3])]).ravel(), [l]])
    names = [f"{k}{i + 1}" for i in range(n) for k in KINDS] + ["l"]
    held = set(s for s in args.fix.split(",") if s)
    free = np.array([k for k, name in enumerate(names) if name not in held])

    def residuals(p_free):
        p = nominal.copy()
        p[free] = p_free
        return (probe_positions(p, q, px, py) - measured).ravel()

    fit = least_squares(residuals, nominal[free], method="lm", xtol=1e-13, ftol=1e-13, gtol=1e-15)
    m, k = fit.fun.size, free.size
    s2 = 2 * fit.cost / (m - k)
    stddev = np.sqrt(np.diag(np.linalg.inv(fit.jac.T @ fit.jac)) * s2)
    for j, index in enumerate(free):
        scale = 180 / np.pi if names[index].startswith(("theta", "alpha")) else 1.0
        print(f"{names[index]:8s} {fit.x[j] * scale:14.6f} ± {stddev[j] * scale:.6f}")
    print(f"rms {np.sqrt(np.mean(fit.fun ** 2)):.6f} mm, {fit.nfev} evaluations, status {fit.status}")
    return 0 if fit.success else 1


if __name__ == "__main__":
    sys.exit(main())
