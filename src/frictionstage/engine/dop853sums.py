"""DOP853's sums, written out (generated: do not edit).

Written by :mod:`frictionstage.engine.dop853gen` from SciPy's DOP853 tableau (Hairer,
Norsett, Wanner); ``python src/frictionstage/engine/dop853gen.py`` writes it again.
Templates for numba, compiled with the loop (:mod:`frictionstage.engine.core`) and called
by the step in :mod:`frictionstage.engine.dop853`.
"""

from __future__ import annotations

__all__ = ["stage_sum", "new_solution", "dense_rows"]


# Long on purpose: one written-out branch per stage, each one pass over the states with
# the stage's coefficients as literals (the module docstring).
def stage_sum(s, y, K, h, tmp, offsets):  # pragma: no cover - compiled
    """The input of stage ``s``, ``tmp = y + h sum_m A[s, m] K[m]``, for the states
    below ``offsets[0]`` and the two from ``offsets[1]``; the others' entries of ``tmp``
    are left as they are.  The thesis model's right-hand side reads the velocities,
    contact and element forces below ``i_z`` and the stage position x, y at ``i_x``:
    ``(i_z, i_x)``; every state is ``(n, n - 2)``."""
    below, pair = offsets
    if s == 1:
        a0 = h * 0.05260015195876773
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k])
    elif s == 2:
        a0 = h * 0.0197250569845379
        a1 = h * 0.0591751709536137
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a1 * K[1, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a1 * K[1, k])
    elif s == 3:
        a0 = h * 0.02958758547680685
        a2 = h * 0.08876275643042054
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a2 * K[2, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a2 * K[2, k])
    elif s == 4:
        a0 = h * 0.2413651341592667
        a2 = h * -0.8845494793282861
        a3 = h * 0.924834003261792
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a2 * K[2, k] + a3 * K[3, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a2 * K[2, k] + a3 * K[3, k])
    elif s == 5:
        a0 = h * 0.037037037037037035
        a3 = h * 0.17082860872947386
        a4 = h * 0.12546768756682242
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k])
    elif s == 6:
        a0 = h * 0.037109375
        a3 = h * 0.17025221101954405
        a4 = h * 0.06021653898045596
        a5 = h * -0.017578125
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k])
    elif s == 7:
        a0 = h * 0.03709200011850479
        a3 = h * 0.17038392571223998
        a4 = h * 0.10726203044637328
        a5 = h * -0.015319437748624402
        a6 = h * 0.008273789163814023
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k]
                + a6 * K[6, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k]
                + a6 * K[6, k])
    elif s == 8:
        a0 = h * 0.6241109587160757
        a3 = h * -3.3608926294469414
        a4 = h * -0.868219346841726
        a5 = h * 27.59209969944671
        a6 = h * 20.154067550477894
        a7 = h * -43.48988418106996
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k]
                + a6 * K[6, k] + a7 * K[7, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k]
                + a6 * K[6, k] + a7 * K[7, k])
    elif s == 9:
        a0 = h * 0.47766253643826434
        a3 = h * -2.4881146199716677
        a4 = h * -0.590290826836843
        a5 = h * 21.230051448181193
        a6 = h * 15.279233632882423
        a7 = h * -33.28821096898486
        a8 = h * -0.020331201708508627
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k]
                + a6 * K[6, k] + a7 * K[7, k] + a8 * K[8, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k]
                + a6 * K[6, k] + a7 * K[7, k] + a8 * K[8, k])
    elif s == 10:
        a0 = h * -0.9371424300859873
        a3 = h * 5.186372428844064
        a4 = h * 1.0914373489967295
        a5 = h * -8.149787010746927
        a6 = h * -18.52006565999696
        a7 = h * 22.739487099350505
        a8 = h * 2.4936055526796523
        a9 = h * -3.0467644718982196
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k]
                + a6 * K[6, k] + a7 * K[7, k] + a8 * K[8, k] + a9 * K[9, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k]
                + a6 * K[6, k] + a7 * K[7, k] + a8 * K[8, k] + a9 * K[9, k])
    elif s == 11:
        a0 = h * 2.273310147516538
        a3 = h * -10.53449546673725
        a4 = h * -2.0008720582248625
        a5 = h * -17.9589318631188
        a6 = h * 27.94888452941996
        a7 = h * -2.8589982771350235
        a8 = h * -8.87285693353063
        a9 = h * 12.360567175794303
        a10 = h * 0.6433927460157636
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k]
                + a6 * K[6, k] + a7 * K[7, k] + a8 * K[8, k] + a9 * K[9, k] + a10 * K[10, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a3 * K[3, k] + a4 * K[4, k] + a5 * K[5, k]
                + a6 * K[6, k] + a7 * K[7, k] + a8 * K[8, k] + a9 * K[9, k] + a10 * K[10, k])
    elif s == 13:
        a0 = h * 0.056167502283047954
        a6 = h * 0.25350021021662483
        a7 = h * -0.2462390374708025
        a8 = h * -0.12419142326381637
        a9 = h * 0.15329179827876568
        a10 = h * 0.00820105229563469
        a11 = h * 0.007567897660545699
        a12 = h * -0.008298
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a6 * K[6, k] + a7 * K[7, k] + a8 * K[8, k]
                + a9 * K[9, k] + a10 * K[10, k] + a11 * K[11, k] + a12 * K[12, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a6 * K[6, k] + a7 * K[7, k] + a8 * K[8, k]
                + a9 * K[9, k] + a10 * K[10, k] + a11 * K[11, k] + a12 * K[12, k])
    elif s == 14:
        a0 = h * 0.03183464816350214
        a5 = h * 0.028300909672366776
        a6 = h * 0.053541988307438566
        a7 = h * -0.05492374857139099
        a10 = h * -0.00010834732869724932
        a11 = h * 0.0003825710908356584
        a12 = h * -0.00034046500868740456
        a13 = h * 0.1413124436746325
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a5 * K[5, k] + a6 * K[6, k] + a7 * K[7, k]
                + a10 * K[10, k] + a11 * K[11, k] + a12 * K[12, k] + a13 * K[13, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a5 * K[5, k] + a6 * K[6, k] + a7 * K[7, k]
                + a10 * K[10, k] + a11 * K[11, k] + a12 * K[12, k] + a13 * K[13, k])
    elif s == 15:
        a0 = h * -0.42889630158379194
        a5 = h * -4.697621415361164
        a6 = h * 7.683421196062599
        a7 = h * 4.06898981839711
        a8 = h * 0.3567271874552811
        a12 = h * -0.0013990241651590145
        a13 = h * 2.9475147891527724
        a14 = h * -9.15095847217987
        for k in range(below):
            tmp[k] = (y[k] + a0 * K[0, k] + a5 * K[5, k] + a6 * K[6, k] + a7 * K[7, k]
                + a8 * K[8, k] + a12 * K[12, k] + a13 * K[13, k] + a14 * K[14, k])
        for k in (pair, pair + 1):
            tmp[k] = (y[k] + a0 * K[0, k] + a5 * K[5, k] + a6 * K[6, k] + a7 * K[7, k]
                + a8 * K[8, k] + a12 * K[12, k] + a13 * K[13, k] + a14 * K[14, k])


def new_solution(y, K, h, ynew, e5, e3):  # pragma: no cover - compiled
    """The step's solution ``ynew = y + h sum_m B[m] K[m]`` and its 5th- and
    3rd-order error estimates ``e5``, ``e3`` (without the factor h), in one pass."""
    b0 = h * 0.054293734116568765
    b5 = h * 4.450312892752409
    b6 = h * 1.8915178993145003
    b7 = h * -5.801203960010585
    b8 = h * 0.3111643669578199
    b9 = h * -0.1521609496625161
    b10 = h * 0.20136540080403034
    b11 = h * 0.04471061572777259
    for k in range(y.shape[0]):
        ynew[k] = (y[k] + b0 * K[0, k] + b5 * K[5, k] + b6 * K[6, k] + b7 * K[7, k]
            + b8 * K[8, k] + b9 * K[9, k] + b10 * K[10, k] + b11 * K[11, k])
        e5[k] = (0.01312004499419488 * K[0, k] + -1.2251564463762044 * K[5, k]
            + -0.4957589496572502 * K[6, k] + 1.6643771824549864 * K[7, k]
            + -0.35032884874997366 * K[8, k] + 0.3341791187130175 * K[9, k]
            + 0.08192320648511571 * K[10, k] + -0.022355307863886294 * K[11, k])
        e3[k] = (-0.18980075407240762 * K[0, k] + 4.450312892752409 * K[5, k]
            + 1.8915178993145003 * K[6, k] + -5.801203960010585 * K[7, k]
            + -0.4226823213237919 * K[8, k] + -0.1521609496625161 * K[9, k]
            + 0.20136540080403034 * K[10, k] + 0.02265179219836082 * K[11, k])


def dense_rows(y, K, h, ynew, F):  # pragma: no cover - compiled
    """The coefficients ``F`` of the 7th-order dense output of the step from
    ``y`` to ``ynew`` with all 16 stages in ``K`` (as SciPy's
    ``Dop853DenseOutput``)."""
    for k in range(y.shape[0]):
        dy = ynew[k] - y[k]
        F[0, k] = dy
        F[1, k] = h * K[0, k] - dy
        F[2, k] = 2.0 * dy - h * (K[12, k] + K[0, k])
        F[3, k] = h * (-8.428938276109013 * K[0, k] + 0.5667149535193777 * K[5, k]
            + -3.0689499459498917 * K[6, k] + 2.38466765651207 * K[7, k]
            + 2.117034582445028 * K[8, k] + -0.871391583777973 * K[9, k]
            + 2.2404374302607883 * K[10, k] + 0.6315787787694688 * K[11, k]
            + -0.08899033645133331 * K[12, k] + 18.148505520854727 * K[13, k]
            + -9.194632392478356 * K[14, k] + -4.436036387594894 * K[15, k])
        F[4, k] = h * (10.427508642579134 * K[0, k] + 242.28349177525817 * K[5, k]
            + 165.20045171727028 * K[6, k] + -374.5467547226902 * K[7, k]
            + -22.113666853125306 * K[8, k] + 7.733432668472264 * K[9, k]
            + -30.674084731089398 * K[10, k] + -9.332130526430229 * K[11, k]
            + 15.697238121770845 * K[12, k] + -31.139403219565178 * K[13, k]
            + -9.35292435884448 * K[14, k] + 35.81684148639408 * K[15, k])
        F[5, k] = h * (19.985053242002433 * K[0, k] + -387.0373087493518 * K[5, k]
            + -189.17813819516758 * K[6, k] + 527.8081592054236 * K[7, k]
            + -11.57390253995963 * K[8, k] + 6.8812326946963 * K[9, k]
            + -1.0006050966910838 * K[10, k] + 0.7777137798053443 * K[11, k]
            + -2.778205752353508 * K[12, k] + -60.19669523126412 * K[13, k]
            + 84.32040550667716 * K[14, k] + 11.99229113618279 * K[15, k])
        F[6, k] = h * (-25.69393346270375 * K[0, k] + -154.18974869023643 * K[5, k]
            + -231.5293791760455 * K[6, k] + 357.6391179106141 * K[7, k]
            + 93.40532418362432 * K[8, k] + -37.45832313645163 * K[9, k]
            + 104.0996495089623 * K[10, k] + 29.8402934266605 * K[11, k]
            + -43.53345659001114 * K[12, k] + 96.32455395918828 * K[13, k]
            + -39.17726167561544 * K[14, k] + -149.72683625798564 * K[15, k])
