# The dense grasp labeller: scenegrasp.grasps.labeller.LabellerConfig(**cfg.labeller).
# Lengths in metres (the object at its metric scale) unless noted; REFERENCE section 7.
n_points: 2048              # surface points labelled per object and scale (REFERENCE 4: N = 2048)
n_approaches: 16            # approach directions tried per point, perpendicular to the baseline
friction: 0.5               # friction coefficient mu of the antipodal (friction-cone) test
open_margin: 0.02           # the hand opens to width + this for the collision check (<= w_max)
max_width_margin: 0.005     # widths above w_max - this are rejected
approach_backoff: 0.05      # length of the straight approach path checked along -a
clearance: 0.002            # clearance required between the open hand and obstacles
collision_tolerance: 0.001  # leaf radius of the adaptive box collision test
sdf_resolution: 96          # distance-field cells along the longest side
sdf_cells_per_wall: 0.0     # > 0: at least this many cells across thin walls (0: off)
sdf_resolution_max: 256     # the cap of that raise, cells along the longest side
ray_offset: 1.0e-05         # ray origin offset inside the surface, x bbox diagonal
# static load test: the pads must hold the object's weight (REFERENCE 7 extended; see labeller.py)
grasp_force: 40.0           # N, squeeze force of each finger
object_density: 500.0       # kg/m^3 of the closed volume (household objects, mostly hollow)
mass_range: [0.05, 1.0]     # kg, clamp of volume x density
moment_safety_factor: 1.5   # margin on the weight's moment
angular_acceleration: 10.0  # rad/s^2 the hand may turn at while carrying the object
up: [0.0, 1.0, 0.0]         # object frame; gravity along -up (canonical objects stand y up)
support_plane: true         # the table under the object's base blocks approaches (scenes stand objects on it)
approach_preference: top_down  # tie-break between equally free approaches: top_down or centroid
