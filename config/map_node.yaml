# Parameters of `ros2 run maptr_ros map_node --ros-args --params-file config/map_node.yaml`.
# Deployment only: classes, dimensions and image normalisation travel with the model file.
# Live (ros2 param set applies them at once): score_threshold.*, max_elements, marker_lifetime_s,
# marker_line_width, skip_without_subscribers, fault_window_s, log_throttle_s. Every other one is
# read at configure; setting it while the node is configured is refused with the reason.
/**:
  ros__parameters:
    autostart: true                                   # configure + activate at start; false: wait for
                                                      # lifecycle transitions (ros2 lifecycle set ...)
    # --- inputs -------------------------------------------------------------------------------
    # Camera names in the model's camera order (nuScenes / MapTRv2: front, front right,
    # front left, back, back left, back right). Each topic name below is relative and goes under
    # each camera's name: <camera>/image_raw/compressed. `-r __ns:=/perception` moves every input
    # and output (/tf, /tf_static and /diagnostics stay global); with no namespace they are
    # /cam_front/... (image_pipeline naming: a driver's image_raw, image_proc's image_rect);
    # remap anything else: -r cam_front/image_raw/compressed:=/sensing/front/compressed.
    cameras: [cam_front, cam_front_right, cam_front_left, cam_back, cam_back_left, cam_back_right]
    compressed: true                                  # true: sensor_msgs/CompressedImage (JPEG/PNG)
    image_topic: image_raw/compressed                 # <camera>/image_raw/compressed, compressed: true
    raw_image_topic: image_raw                        # used when compressed is false (bgr8, rgb8, mono8,
                                                      # mono16, bayer_*8, uyvy/yuv422, yuyv/yuv422_yuy2)
    camera_model: rectified                           # rectified: no distortion, K' = P (K where P = 0),
                                                      # e.g. image_proc's image_rect or nuScenes;
                                                      # raw: undistorted here with K, D (plumb_bob,
                                                      # rational_polynomial, equidistant) into P
    jpeg_reduced_decode: true                         # decode JPEGs at 1/2, 1/4 or 1/8 size when the
                                                      # model input is still covered (DCT scaling)
    camera_info_topic: camera_info                    # "" = no camera_info (rig_file intrinsics)
    camera_info_wait_s: 2.0                           # wait this long for camera_info (from the first
                                                      # frame set) before rig_file intrinsics stand in
    image_qos: sensor_data                            # sensor_data (best effort) | reliable
    image_qos_depth: 5
    # --- model --------------------------------------------------------------------------------
    model_file: ""                                    # "" = shipped weights maptr_ros/weights/tiny_synthetic.pt
    device: cpu                                       # cpu | cuda | cuda:N
    precision: fp32                                   # fp32 | fp16 (cuda only) | bf16 | bf16all | bf16mixed | int8
    backend: torch                                    # torch | torch_compile | onnxruntime | openvino | tensorrt
    torch_threads: 0                                  # 0 = torch's default
    max_elements: 0                                   # top-k before thresholds (0 = model's max_num)
    score_threshold:                                  # per class; "default" for any other class
      default: 0.3
      divider: 0.3
      ped_crossing: 0.3
      boundary: 0.3
      centerline: 0.3
    # --- synchronisation ----------------------------------------------------------------------
    anchor_camera: cam_front                          # its frames trigger sets; outputs carry its stamp
    sync_slop_s: 0.1                                  # max |camera stamp - anchor stamp|
    max_pending_sets: 3                               # anchor frames waiting for the other cameras
    # --- frames and transforms ----------------------------------------------------------------
    base_frame: base_link
    lidar_frame: lidar_top                            # name of the model's frame (x right, y forward)
    lidar_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # its pose in base_frame, x y z qx qy qz qw; all 0
                                                      # = the model file's (else nuScenes lidar_top:
                                                      # [0.943713, 0.0, 1.84023, 0.0, 0.0, -0.7071068,
                                                      # 0.7071068]); a lidar frame on tf is only compared
    output_frame: base_link                           # frame of map/elements and map/markers: any frame
                                                      # on tf at the image stamp (odom, map, ...)
    fixed_frame: odom                                 # ego-motion compensation between cameras (REP 105;
                                                      # map also works; diagnostics say when it is off)
    motion_compensation: true                         # only when fixed_frame is on /tf
    tf_tolerance_s: 0.1                               # larger gap to a timed transform = stale
    tf_cache_s: 10.0
    rig_file: ""                                      # e.g. config/rig_nuscenes.yaml: fills in missing
                                                      # camera_info (scaled to the image) and extrinsics
    # --- tracking and the local map (README "Tracking") ---------------------------------------
    tracking: true                                    # stable instance_id (track id), smoothed points,
                                                      # hysteresis; false: the model's per-frame outputs
    track_gate_m: 1.5                                 # largest Chamfer distance of a match (m)
    track_min_hits: 2                                 # detections before a track is published
    track_max_misses: 3                               # frame sets a track survives undetected
    track_smoothing: 0.25                             # weight of the new detection per point (1 = none)
    track_merge_m: 1.0                                # tracks closer than this: one element (0 = never)
    track_coast: true                                 # publish confirmed tracks while they coast
    local_map: true                                   # map/local in fixed_frame (reliable, transient
                                                      # local), confirmed tracks merged over time
    local_map_period_s: 1.0
    local_map_radius_m: 60.0                          # elements farther from the ego are dropped
    local_map_max_elements: 200                       # the farthest go beyond this
    # --- planner-ready map (docs/lanes.md) ----------------------------------------------------
    lanes: true                                       # map/lanes (maptr_msgs/LaneArray)
    drivable: true                                    # map/drivable (nav_msgs/OccupancyGrid, transient local)
    drivable_resolution: 0.2                          # cell size (m); the grid covers the model's range
    lane_min_width: 2.2                               # borders closer than this bound no lane (m)
    lane_max_width: 5.5                               # farther apart: two lanes (a missed divider), over twice none (m)
    # --- outputs ------------------------------------------------------------------------------
    marker_lifetime_s: 0.25                           # about two frame periods at 12 Hz (0 = forever)
    marker_line_width: 0.15
    output_qos_depth: 10                              # reliable, volatile
    skip_without_subscribers: true                    # no inference while nobody listens
    diagnostics_period_s: 1.0
    fault_window_s: 10.0                              # faults warn while one happened this recently
    log_throttle_s: 5.0
