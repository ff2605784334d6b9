# Physics check settings (scenegrasp.grasps.physics.PhysicsConfig; every field documented
# there). Lengths in metres, times in seconds, forces in newtons.

time_step: 0.004166666666666667  # 1/240 s
sub_steps: 0
solver_iterations: 150
gravity: 9.81
gravity_direction: [0.0, 0.0, -1.0]
finger_force: 40.0
closing_speed: 0.1
pad_friction: 1.0
pad_spinning_friction: 0.002
hand_mass: 0.7
hand_max_force: 2000.0
finger_coupling_force: 500.0
open_margin: 0.02
density: 500.0
mass_range: [0.05, 1.0]
object_friction: 0.8
decomposition: best          # best | vhacd | coacd | convex_hull (best: the tighter of V-HACD and CoACD)
vhacd_resolution: 400000
vhacd_concavity: 0.001
vhacd_max_vertices_per_hull: 64
vhacd_depth: 20
coacd_threshold: 0.05
coacd_mcts_iterations: 60
coacd_mcts_nodes: 10
coacd_preprocess_resolution: 40
cache_dir: ${paths.data_dir}/cache/convex_parts  # convex decompositions, shared by runs
close_time: 0.6
settle_time: 0.15
lift_height: 0.15
lift_time: 0.5
shake_cycles: 3
shake_frequency: 1.5
shake_translation: 0.02
shake_rotation: 0.2
hold_time: 0.25
start_penetration_tol: 0.001
contact_tol: 0.002
early_exit: true
