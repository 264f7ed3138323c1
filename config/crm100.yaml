# gyro_allan parameters for a CRM100 behind its serial bridge. Every node parameter is
# here, with its unit. Loaded by launch/crm100.launch.py and launch/demo.launch.py.
crm100_driver:
  ros__parameters:
    port: /dev/ttyUSB0                  # serial port of the bridge (a /dev/serial/by-id link survives replugging)
    baud: 460800                        # bit/s; 1 kHz of 20-byte frames needs >= 250000
    frame_id: imu_link                  # header.frame_id of imu/data_raw
    axis: z                             # the CRM100's sensitive axis in frame_id: x, y or z
    range_dps: 300.0                    # deg/s; 75, 150, 300 or 900 (the bridge's range byte wins if it differs)
    scale_lsb_per_dps: 0.0              # LSB per deg/s; > 0 overrides the range's 96/48/24/8
    timestamp_source: device            # device: bridge clock anchored to host time (offset + drift); host: receive time
    rate_hz: 100.0                      # Hz, nominal sample rate (covariance from a model, host stamps)
    noise_stddev_rad_s: 0.0             # rad/s per sample for angular_velocity_covariance; 0 = unknown
    noise_model_path: ""                # model.json from gyro-allan analyze; overrides noise_stddev_rad_s
    insensitive_axis_variance_rad2_s2: 1.0e6   # (rad/s)^2 on the two unmeasured axes, so estimators ignore them
    reconnect_period_s: 1.0             # s between attempts to reopen a missing port
    stale_timeout_s: 1.0                # s without a valid frame before diagnostics say STALE
    publisher_depth: 1000               # messages kept for slow reliable subscribers (1 s at 1 kHz)
