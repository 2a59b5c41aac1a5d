"""An independent sympy derivation of the equations of motion, used by the tests to check model.py.

Lagrange's equations from the segment centre positions and rotational kinetic energy (not from
the compact K/mu form of model.py):
    T = sum_i 1/2 m_i |dC_i/dt|^2 + 1/2 J_i phi_i'^2,   V = sum_i m_i g y(C_i)
    M = d^2 T / dq' dq',   d_i = sum_jk (dM_ij/dq_k) q'_j q'_k - dT/dq_i,   f = -dV/dq
and the bed's generalized force from the virtual work of [Rx, Ry] at the ankle and MA on the foot:
    r = (dA/dq)^T [Rx, Ry] + MA (d phi_foot / dq).
Segment centres follow the points of DESIGN.md written out one by one (H, S, W, K, A, E).
sympy is imported inside `derive` only: the FMUs bundle this package but never import this module.
"""

from functools import lru_cache

import numpy as np

from .body import SEGMENTS

PARAMETER_NAMES = tuple(f"m_{s}" for s in SEGMENTS) + tuple(f"J_{s}" for s in SEGMENTS) + tuple(
    f"c_{s}" for s in SEGMENTS) + ("ls", "l1", "l2", "l3", "l5", "g")


@lru_cache(maxsize=1)
def derive():
    """Derive M, d, f and r symbolically; return lambdified numpy functions (cached).

    Returns
    -------
    dict with callables (all arguments scalars or 1-D arrays, parameters in PARAMETER_NAMES order):
        "M"(q (9,), qd (9,), params) -> (9, 9); "d"(q, qd, params) -> (9,); "f"(q, qd, params) -> (9,);
        "r"(q, qd, params, R (3,)) -> (9,)
    """
    import sympy as sp

    q = sp.symbols("x_H y_H phi1:8", real=True)
    qd = sp.symbols("vx_H vy_H w1:8", real=True)
    m = sp.symbols("m1:8", positive=True)
    J = sp.symbols("J1:8", positive=True)
    c = sp.symbols("c1:8", positive=True)
    ls, l1, l2, l3, l5, g = sp.symbols("l_s l_1 l_2 l_3 l_5 g", positive=True)
    Rx, Ry, MA = sp.symbols("R_x R_y M_A", real=True)
    phi = q[2:]

    def e(i):
        return sp.Matrix([sp.sin(phi[i]), -sp.cos(phi[i])])

    H = sp.Matrix([q[0], q[1]])
    S = H + ls * e(0)            # shoulder
    W = H + l1 * e(0)            # neck joint
    K = H + l2 * e(1)            # knee
    A = K + l3 * e(2)            # ankle
    E = S + l5 * e(4)            # elbow
    centres = [H + c[0] * e(0), H + c[1] * e(1), K + c[2] * e(2), A + c[3] * e(3),
               S + c[4] * e(4), E + c[5] * e(5), W + c[6] * e(6)]

    qv, qdv = sp.Matrix(q), sp.Matrix(qd)
    T = 0
    V = 0
    for i, C in enumerate(centres):
        v = C.jacobian(qv) * qdv
        T += sp.Rational(1, 2) * m[i] * (v.T * v)[0, 0] + sp.Rational(1, 2) * J[i] * qd[2 + i] ** 2
        V += m[i] * g * C[1]
    T = sp.expand(T)
    M = sp.hessian(T, qd)
    dT_dq = sp.Matrix([sp.diff(T, qi) for qi in q])
    # d/dt (dT/dq') = M q'' + (dM/dt) q'; with dM/dt = sum_k dM/dq_k q'_k
    Mdot_qd = sp.zeros(9, 1)
    for k in range(9):
        Mdot_qd += sp.diff(M, q[k]) * qdv * qd[k]
    d = Mdot_qd - dT_dq
    f = -sp.Matrix([sp.diff(V, qi) for qi in q])
    r = A.jacobian(qv).T * sp.Matrix([Rx, Ry]) + sp.Matrix([sp.diff(phi[3], qi) for qi in q]) * MA

    params = tuple(m) + tuple(J) + tuple(c) + (ls, l1, l2, l3, l5, g)
    args = (q, qd, params)
    return {
        "M": sp.lambdify(args, M, "numpy", cse=True),
        "d": sp.lambdify(args, d, "numpy", cse=True),
        "f": sp.lambdify(args, f, "numpy", cse=True),
        "r": sp.lambdify(args + ((Rx, Ry, MA),), r, "numpy", cse=True),
    }


def parameters(body, g):
    """Parameter tuple in PARAMETER_NAMES order from a Body and g [m/s^2]."""
    v = body.value
    return (tuple(v(s, "mass") for s in SEGMENTS) + tuple(v(s, "inertia") for s in SEGMENTS)
            + tuple(v(s, "com") for s in SEGMENTS)
            + (v("trunk", "shoulder"), v("trunk", "neck"), v("thigh", "length"), v("shank", "length"),
               v("upper_arm", "length"), float(g)))


def evaluate(body, g, q, qd, reaction=(0.0, 0.0, 0.0)):
    """M (9, 9), d (9,), f (9,), r (9,) of the symbolic model at one state q, qd (9,) [SI]."""
    fn = derive()
    prm = parameters(body, g)
    q, qd = tuple(np.asarray(q, float)), tuple(np.asarray(qd, float))
    M = np.asarray(fn["M"](q, qd, prm), dtype=float)
    d = np.asarray(fn["d"](q, qd, prm), dtype=float).reshape(9)
    f = np.asarray(fn["f"](q, qd, prm), dtype=float).reshape(9)
    r = np.asarray(fn["r"](q, qd, prm, tuple(np.asarray(reaction, float))), dtype=float).reshape(9)
    return M, d, f, r
