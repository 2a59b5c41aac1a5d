within Trampoline.Examples;
model Flight "Torque-free flight: no joint torques, no bed; angular momentum about the centre of mass and energy are conserved"
  // A back-somersault take-off state 1.5 m above the bed with the limbs turning at different
  // rates; the ankles stay above the bed for the whole experiment (1 s), so the bed reaction is 0.
  Trampoline.Athlete athlete(
    x_hip_start = 0.0,
    y_hip_start = 2.5,
    phi_trunk_start = 3.0,
    phi_thigh_start = 0.3,
    phi_shank_start = 0.1,
    phi_foot_start = 1.4,
    phi_upper_arm_start = 2.8,
    phi_forearm_start = 2.6,
    phi_head_start = 3.2,
    vx_hip_start = 0.4,
    vy_hip_start = 4.0,
    w_trunk_start = 3.0,
    w_thigh_start = 4.5,
    w_shank_start = 2.0,
    w_foot_start = -1.0,
    w_upper_arm_start = 6.0,
    w_forearm_start = 5.0,
    w_head_start = 2.5) "The 9-DOF trampolinist";
equation
  athlete.tau_hip = 0;
  athlete.tau_knee = 0;
  athlete.tau_ankle = 0;
  athlete.tau_shoulder = 0;
  athlete.tau_elbow = 0;
  athlete.tau_neck = 0;
  athlete.bed_Rx = 0;
  athlete.bed_Ry = 0;
  athlete.bed_MA = 0;
  annotation (experiment(StartTime = 0, StopTime = 1, Interval = 0.01, Tolerance = 1e-10));
end Flight;
