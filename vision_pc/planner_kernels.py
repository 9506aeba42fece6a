"""The planner's compiled kernels (numba, `cache=True`) and the layout of the arrays they share with
`vision_pc.planner.FootstepPlanner`: the node table's columns (`COL_*`, `ICOL_*`) and the parameter
vector's slots (`Q_*`).

All kernels live in this one file on purpose: numba's on-disk cache is invalidated by edits of the
kernel's own source file only, not by edits of compiled functions it calls elsewhere."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_HALF_PI = math.pi / 2
_TWO_PI = 2 * math.pi


# ---------------------------------------------------------------------------------------------
# Compiled kernels. They all live in this file on purpose: numba's on-disk cache is invalidated by
# edits of the kernel's own source file only, not by edits of compiled functions it calls elsewhere.

# float node table columns
(
    COL_X,
    COL_Y,
    COL_Z,
    COL_YAW,
    COL_C,
    COL_S,
    COL_SIDE,
    COL_NDX,
    COL_NDY,
    COL_NDYAW,
    COL_GX,
    COL_GY,
    COL_NEED,
    COL_CUM,
    COL_SAFE,
    COL_WSUP,
) = range(16)
N_COL = 16
# int node table columns: depth, parent, the depth-1 ancestor (first footstep), map region
ICOL_DEPTH, ICOL_PARENT, ICOL_FIRST, ICOL_REGION = range(4)
# the kernels' parameter vector: config constants (set once per planner) ...
(
    Q_TURN,
    Q_STRIDE,
    Q_STEP_WIDTH,
    Q_GOAL_TOL,
    Q_PROGRESS_STEP,
    Q_INV_SDX,
    Q_INV_SLAT,
    Q_INV_SYAW,
    Q_PROGRESS_W,
    Q_PREF_W,
    Q_SUP_FLOOR,
    Q_SUP_POWER,
    Q_DX_MIN,
    Q_DX_MAX,
    Q_LAT_MIN,
    Q_LAT_MAX,
    Q_YAW_MAX,
    Q_DZ_MAX,
    Q_D2_MAX,
    Q_CLEAR,
    Q_YAW_LIM,
    Q_SIG_DX,
    Q_SIG_LAT,
    Q_SIG_YAW,
    Q_SIG_CHOICE,
    Q_SIG_POS,
    Q_YAW_PER_POS,
    Q_BLEND_MAX,
    Q_HL,
    Q_HW,
    # ... and per plan
    Q_AHEAD,
    Q_ROOT_YAW,
    Q_GOAL_X,
    Q_GOAL_Y,
    Q_GOAL_YAW,
    Q_HEAD_X,
    Q_HEAD_Y,
    Q_SWING_LIMIT,
    Q_SWING_X,
    Q_SWING_Y,
    Q_SWING_R2,
    Q_N_REGION,
    Q_REACH0,
    Q_REACH1,
    Q_REACH_SIG_YAW,
    Q_REACH_LEAVE,
    Q_FIRST_SAFE_W,
) = range(47)
N_Q = 47
# FootprintEvaluator.tables()'s geometry vector
G_A00, G_A01, G_A10, G_A11, G_B0, G_B1, G_W, G_UMAX, G_VMAX, G_MAP_YAW, G_INV_RES = range(11)
NORMALS = np.random.default_rng(0x5EED).standard_normal(1 << 16)  # normal variates by table lookup
# the pose itself first, then offsets (dx, dy, dyaw) around it: where a hint footstep is looked for
NEAR = np.array(
    [(0.0, 0.0, 0.0)]
    + [
        (dx, dy, da)
        for dx in (-0.012, -0.006, 0.0, 0.006, 0.012)
        for dy in (-0.012, -0.006, 0.0, 0.006, 0.012)
        for da in (-0.04, 0.0, 0.04)
        if (dx, dy, da) != (0.0, 0.0, 0.0)
    ]
)

# cache: compiled once into vision_pc/__pycache__; error_model "numpy": float division as IEEE (no
# ZeroDivisionError checks); nogil: other threads of the process (the bus) run during a plan
_jit = njit(cache=True, error_model="numpy", nogil=True)


@_jit
def _wrap1(a: float) -> float:
    return a - _TWO_PI * math.floor((a + math.pi) * (1 / _TWO_PI))


@_jit
def _clamp(a: float, lo: float, hi: float) -> float:
    return lo if a < lo else (hi if a > hi else a)


@_jit
def _cell(geo, x: float, y: float) -> int:
    """Flat index of the padded grid cell under the world point (x, y) (clamped onto the grid)."""
    u = geo[G_A00] * x + geo[G_A01] * y + geo[G_B0]
    v = geo[G_A10] * x + geo[G_A11] * y + geo[G_B1]
    if not u >= 0.0:  # also NaN
        u = 0.0
    elif u > geo[G_UMAX]:
        u = geo[G_UMAX]
    if not v >= 0.0:
        v = 0.0
    elif v > geo[G_VMAX]:
        v = geo[G_VMAX]
    return int(v) * int(geo[G_W]) + int(u)  # truncation == floor for u, v >= 0


@_jit
def _footprint(x, y, yaw, rid0, geo, reg, deep, grade, lu, lv, n_cover, w_ring, w_centre):
    """ValidityTest + Eq. 2 of one pose whose centre cell is of region `rid0` >= 0: (valid, score).

    FootprintEvaluator.footprints for one pose; it stops at the first cover point that fails. A
    centre on the map keeps every footprint point inside the padding (no clipping needed).
    """
    th = yaw - geo[G_MAP_YAW]
    ct, st = math.cos(th), math.sin(th)
    u0 = geo[G_A00] * x + geo[G_A01] * y + geo[G_B0]
    v0 = geo[G_A10] * x + geo[G_A11] * y + geo[G_B1]
    w = int(geo[G_W])
    for j in range(n_cover):
        k = int(v0 + ct * lv[j] + st * lu[j]) * w + int(u0 + ct * lu[j] - st * lv[j])
        if deep[k] != rid0:
            return False, 0.0
    score = w_centre
    for j in range(n_cover, len(lu)):
        k = int(v0 + ct * lv[j] + st * lu[j]) * w + int(u0 + ct * lu[j] - st * lv[j])
        if reg[k] == rid0:
            score += grade[k] * w_ring[j - n_cover]
    return True, score


@_jit
def footprints_kernel(
    x, y, yaw, geo, reg, deep, grade, height, lu, lv, n_cover, w_ring, w_centre, ok, rid, z, score
):
    for i in range(len(x)):
        k = _cell(geo, x[i], y[i])
        r = reg[k]
        h = height[k]
        good, sc = False, 0.0
        if r >= 0 and h == h:
            good, sc = _footprint(
                x[i], y[i], yaw[i], r, geo, reg, deep, grade, lu, lv, n_cover, w_ring, w_centre
            )
        ok[i], score[i] = good, sc
        rid[i] = r if good else -1
        z[i] = h if good else np.nan


@_jit
def prepare_node(T, j, q):
    """Per-node data for sampling node j's children: the nominal step and the progress direction."""
    x, y, yaw, side = T[j, COL_X], T[j, COL_Y], T[j, COL_YAW], T[j, COL_SIDE]
    c, s = math.cos(yaw), math.sin(yaw)
    T[j, COL_C], T[j, COL_S] = c, s
    turn, stride = q[Q_TURN], q[Q_STRIDE]
    if q[Q_AHEAD] > 0:  # the forward-driven bias: straight along the root's heading
        ndyaw = _clamp(q[Q_ROOT_YAW] - yaw, -turn, turn)
        step = stride
        T[j, COL_GX], T[j, COL_GY], T[j, COL_NEED] = q[Q_HEAD_X], q[Q_HEAD_Y], q[Q_PROGRESS_STEP]
    else:  # toward the goal, seen from the feet's midpoint; its yaw near it
        hw = side * (q[Q_STEP_WIDTH] / 2)
        ex = q[Q_GOAL_X] - (x + s * hw)
        ey = q[Q_GOAL_Y] - (y - c * hw)
        dist = math.sqrt(ex * ex + ey * ey)
        inv = 1.0 / max(dist, 1e-9)
        T[j, COL_GX], T[j, COL_GY] = (
            ex * inv,
            ey * inv,
        )  # direction in which the children's progress counts
        # arrived: within the tolerance, or within a stride with the goal already behind the feet
        # (walked past it: close the feet where they are, never turn round to step back onto it)
        arrived = dist < q[Q_GOAL_TOL] or (dist < stride and ex * c + ey * s <= 0.0)
        T[j, COL_NEED] = 0.0 if arrived else min(dist, q[Q_PROGRESS_STEP])
        gyaw = q[Q_GOAL_YAW]
        if gyaw == gyaw and (dist < stride or arrived):
            head = _wrap1(gyaw - yaw)
        elif arrived:
            head = 0.0
        else:
            head = _wrap1(math.atan2(ey, ex) - yaw)
        ndyaw = _clamp(head, -turn, turn)
        hy = yaw + ndyaw
        step = _clamp(ex * math.cos(hy) + ey * math.sin(hy), 0.0, stride)
    ch, sh = math.cos(0.5 * ndyaw), math.sin(0.5 * ndyaw)
    lat = side * -q[Q_STEP_WIDTH]  # the children are on the other side
    T[j, COL_NDX], T[j, COL_NDY], T[j, COL_NDYAW] = (
        ch * step - sh * lat,
        sh * step + ch * lat,
        ndyaw,
    )


@_jit
def insert_node(T, I, pw, q, j, sup, x, y, z, yaw, dx, dy, dyaw, safe, region):
    """Insert node j = (x, y, z, yaw), child of `sup`, reached by step (dx, dy, dyaw); its objective."""
    # the objective's bias terms: preference for the nominal step, progress toward the goal
    ex = (dx - T[sup, COL_NDX]) * q[Q_INV_SDX]
    ey = (dy - T[sup, COL_NDY]) * q[Q_INV_SLAT]
    ez = (dyaw - T[sup, COL_NDYAW]) * q[Q_INV_SYAW]
    pref = math.exp(-0.5 * (ex * ex + ey * ey + ez * ez))
    adv = (x - T[sup, COL_X]) * T[sup, COL_GX] + (y - T[sup, COL_Y]) * T[sup, COL_GY]
    if q[Q_AHEAD] > 0:
        prog = min(adv * (1 / q[Q_PROGRESS_STEP]), 1.0)
    else:
        need = T[sup, COL_NEED]
        prog = min(adv / max(need, 1e-9), 1.0) if need > 0 else 1.0  # 1 at the goal
    prog = max(prog, -1.0)
    T[j, COL_X], T[j, COL_Y], T[j, COL_Z], T[j, COL_YAW] = x, y, z, yaw
    T[j, COL_SIDE] = -T[sup, COL_SIDE]
    T[j, COL_SAFE] = safe
    T[j, COL_CUM] = T[sup, COL_CUM] + safe + q[Q_PROGRESS_W] * prog + q[Q_PREF_W] * pref
    if sup == 0:  # the next landing is the one the robot commits to: its safety counts more
        T[j, COL_CUM] += q[Q_FIRST_SAFE_W] * safe
    d = I[sup, ICOL_DEPTH] + 1
    w = q[Q_SUP_FLOOR] + pref
    power = q[Q_SUP_POWER]
    T[j, COL_WSUP] = (pw[d] if d < len(pw) else 0.0) * (w * w if power == 2.0 else w**power)
    I[j, ICOL_DEPTH], I[j, ICOL_PARENT], I[j, ICOL_REGION] = d, sup, region
    I[j, ICOL_FIRST] = j if sup == 0 else I[sup, ICOL_FIRST]
    prepare_node(T, j, q)


@_jit
def sample_round(
    T,
    I,
    n,
    U,
    B,
    q,
    pw,
    uniform,
    normals,
    cw,
    stats,
    geo,
    box_row,
    bt,
    label,
    reg,
    deep,
    grade,
    height,
    lu,
    lv,
    n_cover,
    w_ring,
    w_centre,
):
    """One round of Algorithm 1: B candidates from the tree's n nodes; the new node count (-1: no
    node may be extended). Every candidate's support is drawn from the tree as it was at the start
    of the round, so going through them one by one builds the tree a batched round would."""
    # RandomSupportFootstep(T): cumulative weights
    acc = 0.0
    for j in range(n):
        acc += T[j, COL_WSUP]
        cw[j] = acc
    if acc <= 0:
        return -1
    cwn = cw[:n]
    n0 = n
    br = min(int(q[Q_N_REGION]), B)
    r0, r1 = int(q[Q_REACH0]), min(int(q[Q_REACH1]), B)
    nb = bt.shape[1]
    cand = np.empty(nb, np.int64)  # reach proposals: the boxes within reach of the support
    reach_r = math.sqrt(q[Q_D2_MAX])
    dx_min, dx_max, lat_min, lat_max = q[Q_DX_MIN], q[Q_DX_MAX], q[Q_LAT_MIN], q[Q_LAT_MAX]
    yaw_max, hl, hw, clear = q[Q_YAW_MAX], q[Q_HL], q[Q_HW], q[Q_CLEAR]
    swing_limit = q[Q_SWING_LIMIT] > 0
    stats[0] += B
    for i in range(B):
        sup = np.searchsorted(cwn, U[0, i] * acc, side="right")
        if sup > n0 - 1:
            sup = n0 - 1
        sx, sy, syaw, c, s = (
            T[sup, COL_X],
            T[sup, COL_Y],
            T[sup, COL_YAW],
            T[sup, COL_C],
            T[sup, COL_S],
        )
        sn = -T[sup, COL_SIDE]
        g0 = normals[int(U[7, i] * 65535.999)]
        g1 = normals[int(U[8, i] * 65535.999)]
        g2 = normals[int(U[9, i] * 65535.999)]
        # RandomFootstep(q_sup): uniform over the box / nominal Gaussian / region-guided
        if uniform[i]:
            dx = dx_min + (dx_max - dx_min) * U[1, i]
            dy = sn * (lat_min + (lat_max - lat_min) * U[2, i])
            dyaw = yaw_max * (2.0 * U[3, i] - 1.0)
        else:
            dx = T[sup, COL_NDX] + q[Q_SIG_DX] * g0
            dy = T[sup, COL_NDY] + q[Q_SIG_LAT] * g1
            dyaw = T[sup, COL_NDYAW] + q[Q_SIG_YAW] * g2
        x = sx + c * dx - s * dy
        y = sy + s * dx + c * dy
        if i < br:
            # the region under a random point around the nominal one, then a pose in its box
            ndx, ndy = T[sup, COL_NDX], T[sup, COL_NDY]
            px, py, pyaw = sx + c * ndx - s * ndy, sy + s * ndx + c * ndy, syaw + T[sup, COL_NDYAW]
            sig = q[Q_SIG_CHOICE]
            g3 = normals[int(U[10, i] * 65535.999)]
            g4 = normals[int(U[11, i] * 65535.999)]
            row = box_row[reg[_cell(geo, px + sig * g3, py + sig * g4)] + 1]
            if row >= 0:
                bx, by, bth, cb, sb = bt[0, row], bt[1, row], bt[2, row], bt[3, row], bt[4, row]
                k = math.floor(
                    (pyaw - bth) * (1 / _HALF_PI) + 0.5
                )  # the box edge closest to the nominal yaw
                if int(k) & 1:  # the sole's long axis along the box's v
                    ru, rv = bt[7, row], bt[8, row]
                else:
                    ru, rv = bt[5, row], bt[6, row]
                ex, ey = px - bx, py - by
                # a quarter exactly at the box centre (the safest place on a convex stone), the
                # rest between it and the nominal point (clamped to fit), with noise; the yaw along
                # the box's edge, turned toward the nominal yaw for half of them
                u6 = U[6, i]
                exact = u6 < 0.25
                lam = 0.0 if exact else U[5, i]
                noise = 0.0 if exact else q[Q_SIG_POS]
                qu = _clamp(cb * ex + sb * ey, -ru, ru)
                qv = _clamp(cb * ey - sb * ex, -rv, rv)
                blend = q[Q_BLEND_MAX]
                qu = (lam * qu if ru < blend else qu) + noise * g0
                qv = (lam * qv if rv < blend else qv) + noise * g1
                al = bth + k * _HALF_PI
                mu = max(2.0 * u6 - 1.0, 0.0)
                lim = q[Q_YAW_LIM]
                dyaw = (
                    _clamp(al + mu * mu * (pyaw - al) - syaw, -lim, lim)
                    + (noise * q[Q_YAW_PER_POS]) * g2
                )
                x = bx + cb * qu - sb * qv
                y = by + sb * qu + cb * qv
                ex, ey = x - sx, y - sy
                dx = c * ex + s * ey
                dy = c * ey - s * ex
        elif i >= r0 and i < r1:
            # a region whose box comes within reach of the support (uniformly among them), the
            # sole along the box axis nearest the nominal yaw, uniformly at a point of the box's
            # room that the support's reachable box (dx, lateral) overlaps: a stone within reach
            # only at one end gets every proposal there
            nc = 0
            own = I[sup, ICOL_REGION] if U[5, i] < q[Q_REACH_LEAVE] else -2
            for r in range(nb):
                if int(bt[15, r]) == own:
                    continue
                ex, ey = bt[0, r] - sx, bt[1, r] - sy
                if math.sqrt(ex * ex + ey * ey) - math.sqrt(bt[13, r] ** 2 + bt[14, r] ** 2) <= (
                    reach_r
                ):
                    cand[nc] = r
                    nc += 1
            if nc == 0:
                continue
            row = cand[min(int(U[4, i] * nc), nc - 1)]
            bx, by, bth, cb, sb = bt[0, row], bt[1, row], bt[2, row], bt[3, row], bt[4, row]
            pyaw = syaw + T[sup, COL_NDYAW]
            k = math.floor((pyaw - bth) * (1 / _HALF_PI) + 0.5)
            if int(k) & 1:
                ru, rv = bt[11, row], bt[12, row]
            else:
                ru, rv = bt[9, row], bt[10, row]
            if ru < 0.0 or rv < 0.0:
                continue  # the sole does not fit this way round
            # the reachable box (dx, lateral) less the soles' overlap: in front of the support
            # sole (dx past its length plus the clearance) or beside it (lateral past its width
            # plus the clearance), one of the two by turns; its corners' bounds in the box frame,
            # cut to the room
            if U[6, i] < 0.5:
                a_lo, a_hi = min(2.0 * hl + clear, dx_max), dx_max
                l_lo, l_hi = lat_min, lat_max
            else:
                a_lo, a_hi = dx_min, dx_max
                l_lo, l_hi = max(2.0 * hw + clear, lat_min), lat_max
            ulo, uhi, vlo, vhi = ru, -ru, rv, -rv
            for ci in range(4):
                pdx = a_lo if ci < 2 else a_hi
                pdy = sn * (l_lo if ci % 2 == 0 else l_hi)
                ex = sx + c * pdx - s * pdy - bx
                ey = sy + s * pdx + c * pdy - by
                pu, pv = cb * ex + sb * ey, cb * ey - sb * ex
                ulo, uhi = min(ulo, pu), max(uhi, pu)
                vlo, vhi = min(vlo, pv), max(vhi, pv)
            ulo, uhi = max(ulo, -ru), min(uhi, ru)
            vlo, vhi = max(vlo, -rv), min(vhi, rv)
            if ulo > uhi or vlo > vhi:
                continue  # no reachable part of this room
            qu = ulo + (uhi - ulo) * U[1, i]
            qv = vlo + (vhi - vlo) * U[2, i]
            # the sole along the box axis or turned toward the nominal yaw (a stone's axis need not
            # be the way on: along an arc the feet must keep turning), uniformly between the two
            lim = q[Q_YAW_LIM]
            al = bth + k * _HALF_PI
            al += U[3, i] * _wrap1(pyaw - al)
            dyaw = _clamp(al - syaw + q[Q_REACH_SIG_YAW] * g2, -lim, lim)
            x = bx + cb * qu - sb * qv
            y = by + sb * qu + cb * qv
            ex, ey = x - sx, y - sy
            dx = c * ex + s * ey
            dy = c * ey - s * ex
        # kinematic reachability (reachability.reachable, dz once z is known). The soles'
        # separation is taken on the support sole's axes only: a lower bound of the
        # separating-axis gap, so the test is slightly conservative
        lat = sn * dy
        if not (
            dx >= dx_min
            and dx <= dx_max
            and lat >= lat_min
            and lat <= lat_max
            and abs(dyaw) <= yaw_max
        ):
            continue
        ca, sa = abs(math.cos(dyaw)), abs(math.sin(dyaw))
        if max(abs(dx) - (hl + hl * ca + hw * sa), abs(dy) - (hw + hl * sa + hw * ca)) < clear:
            continue
        if swing_limit and sup == 0:
            ex, ey = x - q[Q_SWING_X], y - q[Q_SWING_Y]
            if ex * ex + ey * ey > q[Q_SWING_R2]:
                continue
        stats[1] += 1
        # ValidityTest(q_rand, G): the sole centre first (cheap), then the whole footprint
        kc = _cell(geo, x, y)
        rid = label[kc]  # -1 where a sole cannot be centred
        if rid < 0:
            continue
        z = np.float64(height[kc])
        dz = z - T[sup, COL_Z]
        if not (dx * dx + dy * dy + dz * dz <= q[Q_D2_MAX] and abs(dz) <= q[Q_DZ_MAX]):
            continue
        stats[2] += 1
        yaw = syaw + dyaw
        ok, score = _footprint(
            x, y, yaw, rid, geo, reg, deep, grade, lu, lv, n_cover, w_ring, w_centre
        )
        if not ok:
            continue
        stats[3] += 1
        if i < br:
            stats[4] += 1
        insert_node(T, I, pw, q, n, sup, x, y, z, yaw, dx, dy, dyaw, score, rid)
        n += 1
    return n
