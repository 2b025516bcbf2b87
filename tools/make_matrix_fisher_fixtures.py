#!/usr/bin/python3
"""Writes tests/fixtures/so3/matrix_fisher.csv: the matrix Fisher normalising
constant by a direct integration over SO(3), independent of the one-
dimensional Bessel form that src/so3/matrix_fisher.cc evaluates.

For proper singular values s (s1 >= s2 >= |s3|),
    c(s) = int_SO(3) exp(tr(diag(s) Q)) dQ
with the Haar measure of total mass 1. Q = Exp(r n) in exponential
coordinates (r in [0, pi], n on the unit sphere), where the normalised Haar
measure is 2 (1 - cos r) dr dOmega(n) / (8 pi^2), and
    tr(diag(s) Q) = tr(s) - (1 - cos r) n^T K n,
    K = diag(s2 + s3, s1 + s3, s1 + s2) >= 0
(Rodrigues: Q_ii = cos r + (1 - cos r) n_i^2). So
    log c = tr(s) + log int_0^pi 2 (1 - cos r) / (8 pi^2)
                  int_S2 exp(-(1 - cos r) n^T K n) dOmega dr,
integrated with scipy.integrate.quad_vec over r and over mu = n_1, and the
trapezoid rule over the azimuth of n about the first axis (spectrally
accurate for a smooth periodic integrand). The same integration gives
d log c / ds_i = E[Q_ii] = E[cos r + (1 - cos r) n_i^2], the gradient.

Columns: s1, s2, s3, log_c, dlogc_ds1, dlogc_ds2, dlogc_ds3, each printed with
%.17g. The rows run from near-uniform (|s| ~ 1e-3) to peaked (s ~ 400, an
angular spread about the mode near 3 degrees), with negative s3 (det A < 0),
repeated values and s2 + s3 = 0 (no concentration about one axis).

Usage: /usr/bin/python3 tools/make_matrix_fisher_fixtures.py [--out DIR]
(about 30 minutes on one core, mostly the most peaked isotropic rows)
"""

import argparse
import math
import os

import numpy as np
from scipy.integrate import quad_vec

AZIMUTHS = 512
EPSREL = 1e-12


def integrals(s):
    """[c e^-tr(s), E[Q_11], E[Q_22], E[Q_33]] by integration over SO(3)."""
    s = np.asarray(s, dtype=float)
    k = np.array([s[1] + s[2], s[0] + s[2], s[0] + s[1]])
    phi = np.arange(AZIMUTHS) * (2 * math.pi / AZIMUTHS)
    cos_phi, sin_phi = np.cos(phi), np.sin(phi)

    def over_sphere(t):
        # n = (mu, sqrt(1 - mu^2) cos phi, sqrt(1 - mu^2) sin phi).
        def at_mu(mu):
            rho2 = 1.0 - mu * mu
            n2 = np.stack([np.full_like(phi, mu * mu), rho2 * cos_phi ** 2,
                           rho2 * sin_phi ** 2])
            weight = np.exp(-t * (k @ n2))
            mean = weight.mean() * 2 * math.pi
            return np.concatenate([[mean], (n2 * weight).mean(axis=1) *
                                   2 * math.pi])
        value, _ = quad_vec(at_mu, -1.0, 1.0, epsrel=EPSREL, epsabs=0)
        return value  # int dOmega of [1, n_1^2, n_2^2, n_3^2] weighted

    def at_r(r):
        t = 1.0 - math.cos(r)
        sphere = over_sphere(t)
        measure = 2.0 * t / (8 * math.pi ** 2)
        density = sphere[0]
        return measure * np.concatenate(
            [[density], math.cos(r) * density + t * sphere[1:]])

    # Most of the mass lies within a few 1 / sqrt(concentration) of r = 0.
    scale = 1.0 / math.sqrt(1.0 + max(abs(s[0]), 1e-9))
    points = sorted({min(math.pi * 0.999, f * scale) for f in (1, 3, 10)})
    value, _ = quad_vec(at_r, 0.0, math.pi, epsrel=EPSREL, epsabs=0,
                        points=points)
    return value


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=os.path.join(
        os.path.dirname(__file__), "..", "tests", "fixtures", "so3"))
    args = parser.parse_args()
    rows = [
        (1e-3, 5e-4, 2e-4),
        (0.3, 0.1, -0.05),
        (1.0, 1.0, 1.0),
        (1.0, 0.5, -0.2),
        (2.0, 0.0, 0.0),
        (3.0, 3.0, -3.0),
        (5.0, 2.0, 1.0),
        (10.0, 10.0, 10.0),
        (10.0, 4.0, -4.0),
        (20.0, 15.0, 5.0),
        (30.0, 1.0, -0.5),
        (50.0, 50.0, 0.0),
        (80.0, 60.0, 40.0),
        (100.0, 100.0, -100.0),
        (150.0, 120.0, 90.0),
        (200.0, 10.0, 5.0),
        (400.0, 350.0, 300.0),
        (400.0, 400.0, 400.0),
    ]
    path = os.path.join(args.out, "matrix_fisher.csv")
    with open(path, "w") as out:
        out.write("s1,s2,s3,log_c,dlogc_ds1,dlogc_ds2,dlogc_ds3\n")
        for s in rows:
            s1, s2, s3 = s
            assert s1 >= s2 >= abs(s3), s
            value = integrals(s)
            log_c = sum(s) + math.log(value[0])
            gradient = value[1:] / value[0]
            out.write(",".join("%.17g" % x for x in
                               [s1, s2, s3, log_c, *gradient]) + "\n")
            print("s = %s: log c = %.12f, d log c / ds = %s" %
                  (s, log_c, np.array2string(gradient, precision=10)))
    print("wrote", path)


if __name__ == "__main__":
    main()
