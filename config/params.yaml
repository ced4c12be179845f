# rope_caging parameters: a ROS 2 parameter file, also read by `rope-caging --config`.
# Generated from rope_caging/model/params.py (SPECS); lengths in metres, angles in radians.
rope_caging_node:
  ros__parameters:
    # Units of input meshes; they are scaled to metres on load. (one of m, cm, mm, in)
    mesh_units: m
    # Largest accepted object bounding-box diagonal after unit scaling [m]; larger inputs are refused (usually a mesh in millimetres). (range [1e-06, 1000000.0])
    max_object_size: 10.0
    # Smallest accepted object bounding-box diagonal [m]. (range [0.0, 1000000.0])
    min_object_size: 0.001
    # Which connected component to plan on when the input has several: 'largest' (by area) or 'error' (refuse). (one of largest, error)
    component: largest
    # Try to close small open boundaries instead of refusing an open mesh.
    fill_holes: false
    # Face budget of a mesh input: a larger object is decimated (quadric error) to this many faces before planning, and the plan says so; bounds time and memory per input (0 = no limit). (range [0, 100000000])
    max_faces: 100000
    # Up direction in the input frame; the ground is the lowest region along it. [0, 0, 0] (the default): +z for meshes, the support plane's normal for clouds; a non-zero up wins over the plane's normal.
    up: [0.0, 0.0, 0.0]
    # Vertices within this height of the lowest point along 'up' are geodesic sources (the ground) [m]. (range [0.0, 10.0])
    ground_tolerance: 0.002
    # k: number of uniform isovalues i/(k+1)*g_max for initial rings. (range [1, 1000])
    num_isovalues: 50
    # Upper bound on node-operator rounds per ring. (range [1, 1000000])
    max_stretch_rounds: 2000
    # Rings whose points are all within this fraction of the mean edge length of each other are merged (support counted). (range [0.0, 10.0])
    merge_tolerance: 0.25
    # Keep at most this many ranked rings (0 = all). (range [0, 100000])
    max_rings: 0
    # Also stretch seeds from a homology basis of the surface (short loops linked with the solid), so that every handle gets its ring whatever the up direction (a torus lying flat, a mug on its side).
    homology_seeds: true
    cage:
      # A geometric cage (waist) is returned only when escaping needs a loop at least this much longer than the ring (escape_length - length) [m]; the default is above the bumps of the point-cloud reconstruction. (range [0.0, 10.0])
      min_margin: 0.006
      # Also return the rings that do not cage (unstable, neutral, no margin, duplicates of a family) with cage kind 'none', for debugging; they get no grasps.
      keep_all: false
      # Stability test: each ring is pushed this many mean edge lengths sideways along the surface (both sides) and re-stretched. (range [0.1, 100.0])
      perturbation: 2.0
      # Radius of the rope the cages are certified for [m]: a ring where a ball of this radius cannot sit clear of the solid along it (a groove narrower than the rope, a hole it cannot thread), or a waist that loses its margin because the rope cannot reach its bottom, is no cage (reason rope_too_thick); 0 = a rope of no thickness. (range [0.0, 1.0])
      rope_radius: 0.002
    # Grasp samples per ring, evenly spaced by arc length. (range [1, 10000])
    samples_per_ring: 16
    # Return at most this many grasps, best first (0 = all). (range [0, 1000000])
    max_grasps: 0
    # Hand stand-off: the hand origin is tau_g outside the ring point along the inward normal [m]. (range [0.0, 10.0])
    tau_g: 0.02
    # Tip clearance past the ring's far side: the finger tips end this far beyond the ring's largest depth along the approach [m]; keep it above gripper.finger_radius + collision_margin so the curled tips clear the ring. (range [0.0, 10.0])
    tau_f: 0.01
    # Finger-tip inset from the ring's extent along y [m]; the fingers also run this far outside the ring, so a cap or lip must overhang the caged neck by more than this for the closed hand to hold it (loop_too_long). (range [0.0, 10.0])
    tau_tip: 0.002
    # Fixed tool-frame correction applied to every published hand orientation, as a quaternion [x, y, z, w].
    tool_frame_rotation: [0.0, 0.0, 0.0, 1.0]
    gripper:
      # Hand model: 'soft' = the seed's soft hand (two fingers a cable curls at constant curvature; gripper.soft.*), 'rigid' = two straight fingers on an opening palm that hook in (gripper.finger_length, max_opening). (one of soft, rigid)
      model: soft
      # Palm box size along the hand x, y, z axes [m]. (range [0.0, 10.0])
      palm_size: [0.03, 0.09, 0.04]
      # Palm box centre relative to the hand position, in hand axes [m]. (range [-10.0, 10.0])
      palm_offset: [-0.015, 0.0, 0.0]
      # Centre-line length of each soft finger, from its root on the palm face to the tip [m]; a bent (hook) finger needs about tau_g + (the ring's depth along the approach) + tau_f + (half the ring's width) + 2*tau_tip + finger_radius (palm face at the hand position). (range [0.0001, 10.0])
      finger_length: 0.16
      # Radius of each finger (capsule) [m]. (range [1e-05, 1.0])
      finger_radius: 0.006
      # Largest distance between the two finger roots the hand can open to [m]. (range [0.0001, 10.0])
      max_opening: 0.14
      soft:
        # Centre-line length of each soft finger, from its root to its tip [m]; a finger wraps a section of radius up to about finger_length / pi - finger_radius - cage_clearance with its tips meeting. (range [0.0001, 10.0])
        finger_length: 0.05
        # Hand x of the finger roots, on a mount in front of the palm [m]; the ring's near side is tau_g out: the fingers' inner side starts tau_g - root_depth - finger_radius from it (the default: cage_clearance). (range [-10.0, 10.0])
        root_depth: 0.011
        # Distance between the two finger roots along the hand y axis [m] (0: both fingers leave one mount, in opposite directions). (range [0.0, 10.0])
        root_spacing: 0.0
        # Angle of the open (straight) fingers from the approach axis towards their side [rad]: pi/2 = they stand out sideways, 0 = they point along the approach. (range [0.0, 3.14159])
        root_angle: 1.5707963267948966
        # Smallest bending radius of a finger (its tightest constant-curvature curl, at full cable stroke) [m]. (range [0.0001, 10.0])
        min_bend_radius: 0.012
        # Distance of the cable from the finger's centre-line [m]: the stroke that bends a finger by the angle theta is cable_offset * theta. (range [1e-05, 1.0])
        cable_offset: 0.004
        # In the cage configuration each finger stops this far from the ring's section (in the hand plane) [m]. (range [0.0, 1.0])
        cage_clearance: 0.002
        # Largest tilt of the approach from the inward normal, within the ring's plane, tried at a ring whose untilted samples all fail [rad] (0: none). (range [0.0, 1.5])
        max_tilt: 0.5235987755982988
    # Extra clearance required between gripper and object [m]. (range [0.0, 1.0])
    collision_margin: 0.0
    # Pre-grasp stand-off: the open hand starts this far back along -x from the grasp pose and moves straight in; the swept open hand must be collision-free [m]. (range [0.0, 10.0])
    approach_distance: 0.1
    # Obstacle under the object: 'lowest' = the plane through the lowest point along 'up' (on the cloud path: the table plane perception found), 'none' = no support (an object held in the air). (one of lowest, none)
    support_plane: lowest
    # Smallest height of palm, fingers and the approach above the support plane [m]. (range [0.0, 1.0])
    table_clearance: 0.005
    moveit:
      # Comma-separated hand joint names of the moveit_msgs/Grasp postures (the robot's SRDF end-effector joints).
      joint_names: finger_0_joint,finger_1_joint
      # Joint positions of the open hand (pre_grasp_posture), one per joint name. (range [-1000000.0, 1000000.0])
      open_positions: [0.0, 0.0]
      # Joint positions of the closed (caging) hand (grasp_posture), one per joint name. (range [-1000000.0, 1000000.0])
      closed_positions: [1.0, 1.0]
      # time_from_start of the single posture trajectory point [s]. (range [0.0, 1000.0])
      posture_time: 1.0
      # pre_grasp_approach.min_distance; desired_distance is approach_distance [m]. (range [0.0, 10.0])
      approach_min_distance: 0.05
      # post_grasp_retreat.desired_distance (along up) [m]. (range [0.0, 10.0])
      retreat_distance: 0.1
      # post_grasp_retreat.min_distance [m]. (range [0.0, 10.0])
      retreat_min_distance: 0.05
    perception:
      # Workspace box lower corner in the cloud frame; points outside the box are dropped [m]. (range [-1000000.0, 1000000.0])
      crop_min: [-5.0, -5.0, -5.0]
      # Workspace box upper corner in the cloud frame [m]. (range [-1000000.0, 1000000.0])
      crop_max: [5.0, 5.0, 5.0]
      # Voxel down-sampling edge (0 = off); also the spacing of the points that close the bottom [m]. (range [0.0, 1.0])
      voxel_size: 0.002
      # Statistical outlier removal: neighbours compared (0 = off). (range [0, 1000])
      outlier_neighbors: 20
      # Statistical outlier removal: a point is dropped when its mean neighbour distance is this many standard deviations above the average. (range [0.01, 100.0])
      outlier_std: 2.0
      # Find the support plane (RANSAC), remove it and take 'up' from its normal; false: the cloud holds objects only and 'up' is used.
      remove_plane: true
      # RANSAC inlier distance for the support plane; points this close to the plane or under it are removed [m]. (range [1e-05, 1.0])
      plane_distance: 0.005
      # RANSAC iterations for the support plane. (range [10, 1000000])
      plane_iterations: 1000
      # DBSCAN neighbourhood radius that splits the points left into objects [m]. (range [1e-05, 1.0])
      cluster_eps: 0.01
      # DBSCAN core-point neighbour count. (range [1, 100000])
      cluster_min_points: 10
      # Clusters with fewer points are not objects. (range [1, 10000000])
      min_object_points: 200
      # Normal estimation neighbourhood radius [m]. (range [1e-05, 1.0])
      normal_radius: 0.01
      # Normal estimation: at most this many neighbours. (range [3, 1000])
      normal_neighbors: 30
      # Surface reconstruction: 'grid' (Poisson's indicator on a regular grid, its level following the points, marching cubes: a fifth of the octree's time, but more spurious tunnels at 3 mm noise and in single views), 'poisson' (open3d's screened Poisson on an octree), 'auto' (the grid, and 'poisson' again where the grid's surface is open or its tunnels change when its solid is thickened) or 'ball_pivoting' (only where sampling is dense and complete; the holes it leaves are closed with fans). All but ball pivoting close unseen sides. (one of auto, grid, poisson, ball_pivoting)
      method: auto
      # Smoothing: each point is moved onto the plane of this many neighbours whose normals agree (0 = off). (range [0, 1000])
      smooth_neighbors: 20
      # Reconstruction cell size: the grid's cells, or for 'poisson' the octree's finest (0 = from the cloud: 1.5 x the larger of its point spacing and its noise) [m]. (range [0.0, 1.0])
      resolution: 0.0
      # Largest screened Poisson octree depth; the reconstruction cell is never finer than the object's extent / 2^depth. (range [5, 12])
      poisson_depth: 9
      # 'poisson': trim the vertices whose density is below this quantile (0 = off); the holes left are closed with fans. 0.02 shrinks the surface guessed behind a single-view scan. (range [0.0, 0.5])
      density_quantile: 0.0
      # Points up to this height above the support plane outline the object's footprint, which is filled to close the bottom [m]. (range [0.0, 1.0])
      bottom_band: 0.01
      # Tunnels of the reconstruction whose shortest non-separating loop is shorter are noise: cut along the loop and filled (0 = from the cloud: 2 pi x the larger of 1.5 x its noise and the reconstruction cell) [m]. (range [0.0, 1.0])
      min_handle_loop: 0.0
      # A surface point farther than this from every cloud point was not observed; no ring through it is certified (0 = from the cloud: the largest of 5 x spacing, 3 x (noise + spacing) and 1.5 x the cell) [m]. (range [0.0, 1.0])
      observed_distance: 0.0
      # Decimate each object mesh to at most this many faces (0 = no limit). (range [0, 10000000])
      max_faces: 8000
      # Point budget: after voxel down-sampling, a cloud with more points is thinned to this many (a seeded random subset), and the plan says so (0 = no limit). (range [0, 100000000])
      max_points: 300000
      # Random seed of the RANSAC plane fit. (range [0, 2147483647])
      seed: 0
      # Where the sensor is when a cloud comes without one: 'origin' if clouds are in the sensor's own (optical) frame, so normals and the table's up face (0, 0, 0); 'none' orients normals along a spanning tree (thin walls may then fuse). (one of none, origin)
      viewpoint: none
    # Frame of plain shape_msgs/Mesh input on 'mesh_plain' (it has no header); StampedMesh and PointCloud2 inputs carry their own frame.
    mesh_frame_id: world
    # Publish the visualization_msgs/MarkerArray on 'markers'.
    publish_markers: true
    # Include the planned object mesh (TRIANGLE_LIST) in the markers.
    marker_object: true
    # Line width of ring and axis markers [m]. (range [1e-05, 1.0])
    marker_line_width: 0.002
    # Length of each grasp's axis markers [m]. (range [0.0001, 10.0])
    marker_axis_length: 0.03
    # Publish every grasp as a moveit_msgs/Grasp on 'moveit_grasps', in grasp order (needs moveit_msgs; without it the topic is off).
    publish_moveit_grasps: true
    # Also publish the results of service calls on the output topics (as for topic input).
    publish_service_results: true
    # Deadline of one plan, from when planning starts (0 = none): ring stretching stops when it passes and the plan returns the rings certified so far, marked incomplete; a service request's 'timeout' overrides it [s]. (range [0.0, 1000000.0])
    planning_timeout: 0.0
    # Skip a queued topic input whose stamp is older than this when planning would start, measured on the node's clock (0 = never skip) [s]. (range [0.0, 1000000.0])
    max_input_age: 0.0
