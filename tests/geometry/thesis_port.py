"""Literal port of the thesis's procedures ANGLE and TRAN (App. 2(b), MJJ1 lines 65-108; identical in
MJJ3 lines 12-55) and of MJJ3's secondary-node update (MJJ3 lines 442-451). Reference for the tests only.

Scalar Python, statement by statement; ALGOL's ``X2`` is ``X**2``. TRAN is ported as printed
(ALGOL precedence: ``(-CX*CY*CRO)-(CZ*SRO)/CA`` divides the second term only) unless
``beaufait_bracket`` is set, which divides the whole numerator by CA as in Beaufait et al. [150].
"""

from math import cos, sin, sqrt

THESIS_PI = 3.1415929  # MJJ1 line 152, MJJ3 line 423


def angle(alpha, beta, gamma, pi=THESIS_PI):
    """PROCEDURE ANGLE: returns CX, CY, CZ, CRO, SRO (MJJ1 lines 65-87)."""
    al = sqrt((sin(beta) / cos(beta)) ** 2 + 1 / (cos(gamma)) ** 2)          # line 74
    cx = 1 / al                                                              # line 75
    cy = abs((sin(gamma) / cos(gamma)) / al)                                 # line 76
    if gamma < 0:                                                            # line 77
        cy = -cy
    cz = abs(sin(beta) / cos(beta)) / sqrt((1 / cos(beta)) ** 2 + (sin(gamma) / cos(gamma)) ** 2)  # 78-79
    if beta > 0:                                                             # line 80
        cz = -cz
    if alpha == pi / 2:                                                      # line 81
        cro = 1
    else:                                                                    # lines 82-83
        cro = 1 / sqrt((((sin(alpha) / cos(alpha)) ** 2) * (cos(beta)) ** 2) / (cos(gamma)) ** 2 + 1)
    if cro > 1:                                                              # line 84
        cro = 1
    sro = sqrt(1 - cro ** 2)                                                 # line 85
    if alpha < 0:                                                            # line 86
        sro = -sro
    return cx, cy, cz, cro, sro


def tran(cx, cy, cz, cro, sro, beaufait_bracket=False):
    """PROCEDURE TRAN: the YZX transformation matrix C as nested lists (MJJ1 lines 88-108)."""
    ca = sqrt(cx ** 2 + cz ** 2)                                             # line 98
    c = [[0.0] * 3 for _ in range(3)]
    c[0][0] = cx                                                             # line 99
    c[0][1] = cy                                                             # line 100
    c[0][2] = cz                                                             # line 101
    if beaufait_bracket:
        c[1][0] = ((-cx * cy * cro) - (cz * sro)) / ca
        c[1][2] = ((-cy * cz * cro) + (cx * sro)) / ca
        c[2][0] = ((cx * cy * sro) - (cz * cro)) / ca
        c[2][2] = ((cy * cz * sro) + (cx * cro)) / ca
    else:
        c[1][0] = (-cx * cy * cro) - (cz * sro) / ca                         # line 102
        c[1][2] = (-cy * cz * cro) + (cx * sro) / ca                         # line 104
        c[2][0] = (cx * cy * sro) - (cz * cro) / ca                          # line 105
        c[2][2] = (cy * cz * sro) + (cx * cro) / ca                          # line 107
    c[1][1] = ca * cro                                                       # line 103
    c[2][1] = -ca * sro                                                      # line 106
    return c


def mjj3_secondary(c, offset, primary):
    """MJJ3 lines 444-446: XSC = C[1,1]*XS + C[2,1]*YS + C[3,1]*ZS + XPC (and Y, Z)."""
    xs, ys, zs = offset
    return [c[0][j] * xs + c[1][j] * ys + c[2][j] * zs + primary[j] for j in range(3)]
