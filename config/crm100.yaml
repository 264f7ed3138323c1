# gyro_allan parameters for a CRM100 behind its serial bridge. Every node parameter is
# here, with its unit. Loaded by launch/crm100.launch.py and launch/demo.launch.py.
crm100_driver:
  ros__parameters:
    transport: serial                   # serial: the bridge firmware on port; spidev: the CRM100 on the host's SPI bus
    port: /dev/ttyUSB0                  # serial port of the bridge (a /dev/serial/by-id link survives replugging)
    baud: 460800                        # bit/s; 1 kHz of 20-byte frames needs >= 250000
    spi_device: /dev/spidev0.0          # transport spidev: /dev/spidevBUS.CS
    spi_speed_hz: 1000000               # Hz, SPI clock for transport spidev (the CRM100: 0.1 ... 8 MHz, public notes)
    spi_mode: 0                         # SPI mode 0..3 for transport spidev (public code: 0)
    frame_id: imu_link                  # header.frame_id of imu/data_raw
    axis: z                             # the CRM100's sensitive axis in frame_id: x, y or z
    range_dps: 300.0                    # deg/s; 75, 150, 300 or 900 (the bridge's range byte wins if it differs)
    scale_lsb_per_dps: 0.0              # LSB per deg/s; > 0 overrides the range's 96/48/24/8
    timestamp_source: device            # device: bridge clock anchored to host time (offset + drift); host: receive time;
                                        # device_unanchored: bridge clock from the first frame on (emulator faster than real time)
    rate_hz: 100.0                      # Hz, nominal sample rate (covariance from a model, host stamps); checked against the bridge's, WARN beyond 2 %
    noise_stddev_rad_s: 0.0             # rad/s per sample for angular_velocity_covariance; 0 = unknown
    noise_model_path: ""                # model.json from gyro-allan analyze; overrides noise_stddev_rad_s
    insensitive_axis_variance_rad2_s2: 1000000.0   # (rad/s)^2 on the two unmeasured axes, so estimators ignore them
    reconnect_period_s: 1.0             # s between attempts to reopen a missing port
    stale_timeout_s: 1.0                # s without a valid frame before diagnostics say STALE
    publisher_depth: 1000               # messages kept for slow reliable subscribers (1 s at 1 kHz)

imu_recorder:
  ros__parameters:
    output_dir: gyro_allan_recording    # directory of rosbag2 segments (segment_NNNN_<time>/) and quality.json
    target_duration_s: 3600.0           # s of sensor time to record; then recording/done is published
    topic: imu/data_raw                 # sensor_msgs/Imu to record
    axes: z                             # axes recorded for analysis, the CLI syntax (gyro, accel, all, x,z, accel:z); its gyro axes get the motion check
    flush_period_s: 1.0                 # s of wall time between commits: the most a SIGKILL can lose (of a real-time sensor's data)
    auto_start: true                    # start at launch; else call ~/start (std_srvs/Trigger)
    motion_threshold_sigma: 10.0        # rate beyond this many per-sample sigma of the static reference = motion
    subscriber_depth: 5000              # messages queued for the recorder (50 s at 100 Hz)
    stop_when: [""]                     # stop early once every TERM:PCT% target is reached on every axis, e.g. ["bias_instability:3%"]; "" = none
    live_fit_period_s: 60.0             # s of sensor time between live refits (recording/progress, live_allan.png)
    live_plot: true                     # draw live_allan.png at every live refit

noise_analysis:
  ros__parameters:
    bag_path: ""                        # offline: analyse this bag (ROS 1, rosbag2 sqlite3/mcap) at start
    recording_dir: ""                   # offline: analyse this recorder output directory at start
    model_path: ""                      # simulation only: publish imu/simulated from this model.json
    output_dir: gyro_allan_analysis     # model.json, imu.yaml, allan.png, summary.json
    imu_topic: imu/data_raw             # topic inside the recording or bag, and the one republished as imu/data
    axes: z                             # axes to fit, the CLI syntax: gyro, accel, all, x,z or accel:z (a CRM100: z)
    exit_after_analysis: false          # offline scenes: exit after one analysis (0 published, 2 bad input, 1 failed)
    imu_frame_id: ""                    # bag_path, recording_dir: only the messages of this header.frame_id ("" = the topic's only frame)
    keep_motion: false                  # bag_path: analyse every sample (default: motion over 10 sigma cut out, as the recorder cuts it, and said)
    republish_covariance: true          # publish imu/data = imu/data_raw with the fitted angular-velocity variance
    publish_simulated: true             # publish imu/simulated from the fitted model's kept terms
    simulated_rate_hz: 0.0              # Hz; 0 = the recording's rate
    simulation_seed: 0                  # seed of imu/simulated (the same seed gives the same samples)
    simulated_frame_id: imu_link        # header.frame_id of imu/simulated and hardware_id of noise/parameters
    ekf_targets: [""]                   # node names to push parameters to by SetParameters; "" = none
    ekf_parameter_map: ["angle_random_walk:gyro_noise_density:rad/s/sqrt(Hz)"]   # "[gyro_x.]term:parameter:unit"; no axis = the worst analysed axis; term imu_variance = per-sample variance
    push_retry_period_s: 2.0            # s between push attempts
    push_max_attempts: 10               # attempts per target before giving up (reported, not fatal)
