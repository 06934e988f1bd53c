# Panda arm + mount + Allegro right hand, on a table. World W: origin on the table top under the
# Panda base, +z up, +x towards the workspace.
directives:
- add_model:
    name: table
    file: package://franka_allegro/table.sdf
- add_weld:
    parent: world
    child: table::table_top
- add_model:
    name: panda
    file: package://franka_allegro/panda_arm.urdf
- add_weld:
    parent: world
    child: panda::panda_link0
- add_model:
    name: allegro_mount
    file: package://franka_allegro/allegro_mount.urdf
- add_weld:
    parent: panda::panda_link8
    child: allegro_mount::allegro_mount
- add_model:
    name: allegro
    file: package://franka_allegro/allegro_hand_right.urdf
- add_weld:
    parent: allegro_mount::allegro_mount_tool
    child: allegro::hand_root
# The hand and its mount never collide with the wrist links panda_link6..8.
- add_collision_filter_group:
    name: hand_and_mount
    members: [allegro_mount::allegro_mount, allegro_mount::allegro_mount_tool]
    member_groups: [allegro::hand_all]
    ignored_collision_filter_groups: [panda::wrist]
