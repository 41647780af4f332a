# ruff: noqa: E501  (URDF templates read better on one line)
"""Generate the object URDFs in ``kflog/sim/assets`` (outputs are committed).

Run ``python -m kflog.sim._make_assets`` after changing a dimension here.
"""
from pathlib import Path

OUT = Path(__file__).resolve().parent / "assets"


def box(name, size, xyz, rgba=None, collide=True):
    s = " ".join(f"{v:.4f}" for v in size)
    o = " ".join(f"{v:.4f}" for v in xyz)
    vis = f"""    <visual><origin xyz="{o}"/><geometry><box size="{s}"/></geometry><material name="{name}"/></visual>\n"""
    col = f"""    <collision><origin xyz="{o}"/><geometry><box size="{s}"/></geometry></collision>\n""" if collide else ""
    return vis + col


def material(name, rgba):
    return f'  <material name="{name}"><color rgba="{" ".join(map(str, rgba))}"/></material>\n'


def inertial(mass, xyz, size):
    ix = mass / 12 * (size[1] ** 2 + size[2] ** 2)
    iy = mass / 12 * (size[0] ** 2 + size[2] ** 2)
    iz = mass / 12 * (size[0] ** 2 + size[1] ** 2)
    o = " ".join(f"{v:.4f}" for v in xyz)
    return (f'    <inertial><origin xyz="{o}"/><mass value="{mass}"/>'
            f'<inertia ixx="{ix:.6f}" ixy="0" ixz="0" iyy="{iy:.6f}" iyz="0" izz="{iz:.6f}"/></inertial>\n')


def hinged_box(name, depth, width, height, wall, lid_t, lip, lid_mass, rgba, lid_rgba):
    """Open-top box, origin at bottom centre, x away from the robot; lid hinged at the back top edge."""
    d, w, h, t = depth, width, height, wall
    parts = [
        box("body", (d, w, t), (0, 0, t / 2)),
        box("body", (t, w, h), (d / 2 - t / 2, 0, h / 2)),
        box("body", (t, w, h), (-d / 2 + t / 2, 0, h / 2)),
        box("body", (d, t, h), (0, w / 2 - t / 2, h / 2)),
        box("body", (d, t, h), (0, -w / 2 + t / 2, h / 2)),
    ]
    lid_len = d + lip
    lid_size = (lid_len, w, lid_t)
    lid_c = (-lid_len / 2, 0, lid_t / 2)
    return f"""<?xml version="1.0"?>
<!-- kflog {name}: open-top box {d} x {w} x {h} m (x depth, away from the robot), wall {t} m.
     Frame: origin at the centre of the bottom, on the table; x away from the robot, z up.
     Lid: revolute joint 'lid_hinge' on the back top edge (x = {d / 2}, z = {h}), axis +y:
     q = 0 closed, q > 0 lifts the front edge. The lid overhangs the front wall by {lip} m
     (the front lip). -->
<robot name="{name}">
{material("body", rgba)}{material("lid", lid_rgba)}  <link name="base">
{inertial(1.0, (0, 0, h / 2), (d, w, h))}{"".join(parts)}  </link>
  <link name="lid">
{inertial(lid_mass, lid_c, lid_size)}{box("lid", lid_size, lid_c)}  </link>
  <joint name="lid_hinge" type="revolute">
    <parent link="base"/><child link="lid"/>
    <origin xyz="{d / 2:.4f} 0 {h:.4f}"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="2.0" effort="10" velocity="5"/>
    <dynamics damping="0.02" friction="0.0"/>
  </joint>
</robot>
"""


def cabinet():
    d, w, h = 0.30, 0.40, 0.20
    t = 0.012
    dh = 0.10  # drawer front height (top part of the cabinet)
    dd, dw = 0.26, 0.34  # drawer tray depth and width
    front_x = -d / 2
    bar_gap, bar_d, bar_h, bar_w = 0.045, 0.015, 0.015, 0.14
    zc = h - 0.035  # handle height
    body = [
        box("wood", (d, w, h - dh), (0, 0, (h - dh) / 2)),  # lower solid part
        box("wood", (d - t, w, t), (t / 2, 0, h - t / 2)),  # top plate
        box("wood", (t, w, dh), (d / 2 - t / 2, 0, h - dh / 2)),  # back
        box("wood", (d, t, dh), (0, w / 2 - t / 2, h - dh / 2)),  # sides
        box("wood", (d, t, dh), (0, -w / 2 + t / 2, h - dh / 2)),
    ]
    dz0 = h - dh  # drawer bottom
    drawer = [
        box("drawer", (t, w - 2 * t - 0.004, dh - t - 0.004), (front_x + t / 2, 0, dz0 + (dh - t) / 2)),
        box("drawer", (dd, dw, 0.008), (front_x + t + dd / 2, 0, dz0 + 0.006)),
        box("drawer", (dd, 0.008, 0.05), (front_x + t + dd / 2, dw / 2, dz0 + 0.03)),
        box("drawer", (dd, 0.008, 0.05), (front_x + t + dd / 2, -dw / 2, dz0 + 0.03)),
        box("drawer", (0.008, dw, 0.05), (front_x + t + dd, 0, dz0 + 0.03)),
        box("handle", (bar_gap, 0.015, bar_h), (front_x - bar_gap / 2, bar_w / 2 - 0.0075, zc)),
        box("handle", (bar_gap, 0.015, bar_h), (front_x - bar_gap / 2, -bar_w / 2 + 0.0075, zc)),
        box("handle", (bar_d, bar_w, bar_h), (front_x - bar_gap - bar_d / 2, 0, zc)),
    ]
    return f"""<?xml version="1.0"?>
<!-- kflog cabinet: {d} x {w} x {h} m with a drawer in its top {dh} m.
     Frame: origin at the centre of the bottom, on the table; x away from the robot, z up.
     The drawer front is at x = {front_x}; a bar handle ({bar_w} m wide, {bar_d} m thick) stands
     {bar_gap} m in front of it at z = {zc}. Joint 'drawer_slide' is prismatic along -x:
     q = 0 closed, q = 0.22 fully out. -->
<robot name="cabinet">
{material("wood", (0.55, 0.38, 0.22, 1))}{material("drawer", (0.75, 0.6, 0.4, 1))}{material("handle", (0.2, 0.2, 0.2, 1))}  <link name="base">
{inertial(5.0, (0, 0, h / 2), (d, w, h))}{"".join(body)}  </link>
  <link name="drawer">
{inertial(0.6, (front_x + 0.13, 0, dz0 + 0.03), (dd, dw, 0.06))}{"".join(drawer)}  </link>
  <joint name="drawer_slide" type="prismatic">
    <parent link="base"/><child link="drawer"/>
    <origin xyz="0 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.22" effort="50" velocity="1"/>
    <dynamics damping="2.0" friction="0.0"/>
  </joint>
</robot>
"""


def table():
    return f"""<?xml version="1.0"?>
<!-- kflog table: a 1.4 x 1.6 x 0.04 m slab whose top face is the world plane z = 0;
     the robot is mounted on it at the origin. -->
<robot name="table">
{material("table", (0.82, 0.82, 0.78, 1))}  <link name="base">
{inertial(0.0, (0.3, 0, -0.02), (1.4, 1.6, 0.04))}{box("table", (1.4, 1.6, 0.04), (0.3, 0, -0.02))}  </link>
</robot>
"""


def main() -> None:
    """Write every URDF."""
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "box1.urdf").write_text(hinged_box("box1", 0.14, 0.18, 0.08, 0.008, 0.008, 0.012, 0.15,
                                              (0.2, 0.45, 0.75, 1), (0.35, 0.6, 0.9, 1)))
    (OUT / "box2.urdf").write_text(hinged_box("box2", 0.20, 0.26, 0.12, 0.01, 0.01, 0.035, 0.2,
                                              (0.75, 0.35, 0.2, 1), (0.9, 0.55, 0.3, 1)))
    (OUT / "cabinet.urdf").write_text(cabinet())
    (OUT / "table.urdf").write_text(table())


if __name__ == "__main__":
    main()
