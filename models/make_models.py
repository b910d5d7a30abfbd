#!/usr/bin/env python3
"""Generate the two URDF models from MODEL.md §1 dimensions and masses.

The URDF files are committed; this script documents where every number comes
from and regenerates them (python3 models/make_models.py). Frames: z up, the
motion axis is y, SI units. Inertias are those of the collision boxes and
spheres (uniform density within each link), about the link's centre of mass.
"""
import math
import pathlib

HERE = pathlib.Path(__file__).parent


def box_inertia(m, sx, sy, sz):
    return (m / 12 * (sy**2 + sz**2), m / 12 * (sx**2 + sz**2), m / 12 * (sx**2 + sy**2))


def sphere_inertia(m, r):
    i = 0.4 * m * r * r
    return (i, i, i)


def f(x):
    return f"{x:.9g}"


def vec(v):
    return " ".join(f(x) for x in v)


def inertial(m, xyz, inertia):
    ixx, iyy, izz = inertia
    return (f'    <inertial>\n      <origin xyz="{vec(xyz)}" rpy="0 0 0"/>\n      <mass value="{f(m)}"/>\n'
            f'      <inertia ixx="{f(ixx)}" ixy="0" ixz="0" iyy="{f(iyy)}" iyz="0" izz="{f(izz)}"/>\n    </inertial>\n')


def geom(kind, name, xyz, rpy, shape, material=None):
    mat = f'\n      <material name="{material}"/>' if material and kind == "visual" else ""
    return (f'    <{kind} name="{name}">\n      <origin xyz="{vec(xyz)}" rpy="{vec(rpy)}"/>\n'
            f'      <geometry>{shape}</geometry>{mat}\n    </{kind}>\n')


def both(name, xyz, rpy, shape, material):
    return geom("visual", name, xyz, rpy, shape, material) + geom("collision", name, xyz, rpy, shape)


def box(s):
    return f'<box size="{vec(s)}"/>'


def sphere(r):
    return f'<sphere radius="{f(r)}"/>'


def link(name, body):
    return f'  <link name="{name}">\n{body}  </link>\n'


def joint(name, kind, parent, child, xyz, axis=None, limit=None):
    a = f'\n    <axis xyz="{vec(axis)}"/>' if axis else ""
    lim = (f'\n    <limit lower="{f(limit[0])}" upper="{f(limit[1])}" effort="{f(limit[2])}" velocity="{f(limit[3])}"/>'
           if limit else "")
    return (f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            f'    <origin xyz="{vec(xyz)}" rpy="0 0 0"/>{a}{lim}\n  </joint>\n')


MATERIALS = ('  <material name="aluminium"><color rgba="0.75 0.75 0.78 1"/></material>\n'
             '  <material name="piezo"><color rgba="0.85 0.55 0.2 1"/></material>\n'
             '  <material name="nylon"><color rgba="0.95 0.95 0.9 1"/></material>\n'
             '  <material name="acrylic"><color rgba="0.6 0.8 0.95 0.6"/></material>\n')


def tripod():
    # MODEL §1A: leg L x W x H = 28.6 x 12.7 x 0.51 mm, M_l = 2.81 g, M_t = 27.6 g.
    # (7600 kg/m³ x L W H = 1.41 g: the quoted leg mass includes the electrodes
    # and clamp; the given 2.81 g is used.)
    # Layout: the bimorphs lie horizontally, long axis along x, width W
    # vertical, bending (tip deflection) along y; each carries a nylon sphere
    # under its free end. Hanging 28.6 mm legs vertically would put the centre
    # of mass so high that friction (μ up to 0.62) tips the tripod over its
    # front legs; lying flat, the centre of mass is W/2 + 2r = 9.4 mm above
    # the track and μ_s h = 5.8 mm stays inside the 8 mm lever arm.
    L, W, H = 28.6e-3, 12.7e-3, 0.51e-3
    m_leg, m_total = 2.81e-3, 27.6e-3
    r_tip = 1.5e-3
    m_tip = 4 / 3 * math.pi * r_tip**3 * 1150.0  # nylon sphere
    m_body = m_total - 3 * (m_leg + m_tip)
    plate_t = 3e-3
    cross = ((0.0, 10e-3, 0.0), (40e-3, 8e-3, plate_t))  # crossbar of the T
    stem = ((0.0, -4e-3, 0.0), (8e-3, 20e-3, plate_t))   # stem of the T
    # (mount x, mount y, direction along x) of each leg.
    # Leg 3 is clamped on a short arm at the stem's end so that its tip lies on
    # the symmetry plane x = 0: the tip triangle is mirror-symmetric and the
    # friction forces exert no yaw torque on a level track.
    mounts = [(-20e-3, 10e-3, -1.0), (20e-3, 10e-3, 1.0), (-(L - r_tip), -14e-3, 1.0)]
    tips = [(x + s * (L - r_tip), y) for x, y, s in mounts]
    # Equal load sharing on a level track (MODEL §1A: M_t g/3 per leg) needs the
    # whole device's centre of mass over the centroid of the tip triangle. The
    # body's own centre of mass (plate plus electronics) is placed so that it is.
    cx = sum(x for x, _ in tips) / 3
    cy = sum(y for _, y in tips) / 3
    legs_com = [(x + s * L / 2, y) for x, y, s in mounts]
    m_leg_tip = [(m_leg, (x, y)) for x, y in legs_com] + [(m_tip, t) for t in tips]
    bx = (m_total * cx - sum(m * p[0] for m, p in m_leg_tip)) / m_body
    by = (m_total * cy - sum(m * p[1] for m, p in m_leg_tip)) / m_body
    body_com = (bx, by, 0.0)
    # Body inertia: the two plate boxes (mass by volume) about body_com.
    vols = [s[0] * s[1] * s[2] for _, s in (cross, stem)]
    ixx = iyy = izz = 0.0
    for (c, s), v in zip((cross, stem), vols):
        m = m_body * v / sum(vols)
        b = box_inertia(m, *s)
        dx, dy, dz = (c[i] - body_com[i] for i in range(3))
        ixx += b[0] + m * (dy * dy + dz * dz)
        iyy += b[1] + m * (dx * dx + dz * dz)
        izz += b[2] + m * (dx * dx + dy * dy)
    out = ['<?xml version="1.0"?>\n<!-- Generated by models/make_models.py from MODEL.md §1A. -->\n',
           '<robot name="tripod_stepper">\n', MATERIALS]
    body = inertial(m_body, body_com, (ixx, iyy, izz))
    body += both("crossbar", cross[0], (0, 0, 0), box(cross[1]), "aluminium")
    body += both("stem", stem[0], (0, 0, 0), box(stem[1]), "aluminium")
    out.append(link("body", body))
    for i, (x, y, s) in enumerate(mounts, start=1):
        leg = inertial(m_leg, (s * L / 2, 0, 0), box_inertia(m_leg, L, H, W))
        leg += both(f"leg_{i}", (s * L / 2, 0, 0), (0, 0, 0), box((L, H, W)), "piezo")
        out.append(link(f"leg_{i}", leg))
        tip = inertial(m_tip, (0, 0, 0), sphere_inertia(m_tip, r_tip))
        tip += both(f"sphere_{i}", (0, 0, 0), (0, 0, 0), sphere(r_tip), "nylon")
        out.append(link(f"tip_{i}", tip))
        out.append(joint(f"leg_{i}_mount", "fixed", "body", f"leg_{i}", (x, y, 0)))
        out.append(joint(f"tip_{i}_deflection", "prismatic", f"leg_{i}", f"tip_{i}", (s * (L - r_tip), 0, -W / 2 - r_tip),
                         axis=(0, 1, 0), limit=(-250e-6, 250e-6, 1.0, 1.0)))
    out.append("</robot>\n")
    (HERE / "tripod_stepper.urdf").write_text("".join(out))


def groove_flanks(gamma, d_sphere, r_sphere):
    """Flank boxes of the stage's downward V-ridge for contact angle gamma.

    The ridge apex runs along y at the stage frame's origin; the left flank's
    outward normal is (-cos γ, 0, -sin γ), the right one mirrored. Returns
    (name, centre, rpy, size) in the stage frame."""
    length, width, thick = 20e-3, 4e-3, 1e-3
    out = []
    for side, s in (("groove_left", -1.0), ("groove_right", 1.0)):
        u = (s * math.sin(gamma), 0.0, math.cos(gamma))         # up the slope from the apex
        n = (s * math.cos(gamma), 0.0, -math.sin(gamma))        # outward normal
        c = tuple(u[i] * width / 2 - n[i] * thick / 2 for i in range(3))
        beta = -s * (math.pi / 2 - gamma)                         # rotation about y
        out.append((side, c, (0.0, beta, 0.0), (width, length, thick)))
    return out


def stage():
    # MODEL §1B: stage 6 g on two stack tips, two spheres per tip in a groove at
    # γ_c = 0.908 rad; stroke 0–17 µm.
    gamma = 0.908
    m_stage, m_tip = 6e-3, 0.5e-3
    r_s, d_s = 1.0e-3, 2.5e-3          # sphere radius, half spacing of a tip's pair
    # Spheres sit on 3 mm pins above the tip plate, so that the groove's apex
    # clears the plate for contact angles down to 0.5 rad (the study's range).
    pin = 3.0e-3
    stack = (6e-3, 4e-3, 9e-3)
    ys = [-6e-3, 6e-3]
    tip_plate = (6e-3, 3e-3, 1e-3)
    out = ['<?xml version="1.0"?>\n<!-- Generated by models/make_models.py from MODEL.md §1B. -->\n',
           '<robot name="dual_stack_stage">\n', MATERIALS]
    out.append(link("world", ""))
    base = inertial(0.2, (0, 0, -2.5e-3), box_inertia(0.2, 30e-3, 30e-3, 5e-3))
    base += both("base", (0, 0, -2.5e-3), (0, 0, 0), box((30e-3, 30e-3, 5e-3)), "aluminium")
    out.append(link("base", base))
    out.append(joint("base_mount", "fixed", "world", "base", (0, 0, 0)))
    for i, y in enumerate(ys, start=1):
        m_stack = 2e-3
        st = inertial(m_stack, (0, 0, stack[2] / 2), box_inertia(m_stack, *stack))
        st += both(f"stack_{i}", (0, 0, stack[2] / 2), (0, 0, 0), box(stack), "piezo")
        out.append(link(f"stack_{i}", st))
        out.append(joint(f"stack_{i}_mount", "fixed", "base", f"stack_{i}", (0, y, 0)))
        # Tip: a plate with two spheres on top at x = ±d.
        tip = inertial(m_tip, (0, 0, tip_plate[2] / 2), box_inertia(m_tip, *tip_plate))
        tip += both(f"tip_{i}_plate", (0, 0, tip_plate[2] / 2), (0, 0, 0), box(tip_plate), "aluminium")
        for side, s in (("left", -1), ("right", 1)):
            tip += geom("visual", f"tip_{i}_pin_{side}", (s * d_s, 0, tip_plate[2] + pin / 2), (0, 0, 0),
                        f'<cylinder radius="{f(0.3e-3)}" length="{f(pin)}"/>', "aluminium")
            tip += both(f"tip_{i}_sphere_{side}", (s * d_s, 0, tip_plate[2] + pin), (0, 0, 0), sphere(r_s), "nylon")
        out.append(link(f"tip_{i}", tip))
        out.append(joint(f"stack_{i}_extension", "prismatic", f"stack_{i}", f"tip_{i}", (0, 0, stack[2]),
                         axis=(0, 1, 0), limit=(-8.5e-6, 8.5e-6, 50.0, 1.0)))
    # Stage: plate above the ridge; the frame origin is on the ridge apex.
    plate = (20e-3, 20e-3, 3e-3)
    # 4.5 mm above the apex: clear of the spheres for contact angles down to 0.5 rad.
    plate_z = 4.5e-3 + plate[2] / 2
    st = inertial(m_stage, (0, 0, plate_z), box_inertia(m_stage, *plate))
    st += both("stage_plate", (0, 0, plate_z), (0, 0, 0), box(plate), "acrylic")
    for name, c, rpy, size in groove_flanks(gamma, d_s, r_s):
        st += both(name, c, rpy, box(size), "acrylic")
    out.append(link("stage", st))
    # Rest height of the apex: each flank plane at distance r_s from its sphere
    # centre (sphere centres at z = stack + plate + pin, x = ±d_s).
    z_c = stack[2] + tip_plate[2] + pin
    z_apex = z_c - (d_s * math.cos(gamma) - r_s) / math.sin(gamma)
    out.append(joint("stage_float", "floating", "world", "stage", (0, 0, z_apex)))
    out.append("</robot>\n")
    (HERE / "dual_stack_stage.urdf").write_text("".join(out))


if __name__ == "__main__":
    tripod()
    stage()
