within Trampoline.Examples;
model Drop "Drop onto the bed: standing straight, arms up, falling at 6 m/s; the posture is held by joint springs and dampers"
  // The Athlete and the Bed coupled as in the FMU co-simulation (ankle kinematics to the bed,
  // reactions back), but solved as one system. Every joint torque is a linear spring-damper about
  // the initial joint angle: tau_j = -k_j (theta_j - theta_j0) - c_j theta_j', with the joint angle
  // theta = B q = phi_distal - phi_proximal (B = (B^T)^T, paper Eq. B.2d).
  import Trampoline.Units;
  parameter Units.RotationalSpringConstant k_joint[6] = {1500, 1500, 200, 300, 100, 200} "joint stiffnesses {hip, knee, ankle, shoulder, elbow, neck}";
  parameter Units.RotationalDampingConstant c_joint[6] = {60, 60, 3, 10, 3, 5} "joint dampings {hip, knee, ankle, shoulder, elbow, neck}";
  Trampoline.Athlete athlete "The 9-DOF trampolinist, default initial state: ankles 0.068 m above the bed, falling at 6 m/s";
  Trampoline.Bed bed "The trampoline bed, coefficients of the paper";
  Units.Angle theta[6] "joint angles phi_distal - phi_proximal {hip, knee, ankle, shoulder, elbow, neck}";
  Units.AngularVelocity theta_rate[6] "joint angular rates";
protected
  final parameter Real B[6, 7] = transpose(athlete.BT[3:9, :]) "joint angles from segment angles, theta = B phi";
  final parameter Units.Angle theta0[6] = B * {athlete.phi_trunk_start, athlete.phi_thigh_start, athlete.phi_shank_start, athlete.phi_foot_start, athlete.phi_upper_arm_start, athlete.phi_forearm_start, athlete.phi_head_start} "joint angles held by the springs (the initial posture)";
equation
  theta = B * athlete.phi;
  theta_rate = B * athlete.w;
  {athlete.tau_hip, athlete.tau_knee, athlete.tau_ankle, athlete.tau_shoulder, athlete.tau_elbow, athlete.tau_neck} = -k_joint .* (theta - theta0) - c_joint .* theta_rate;
  // Athlete -> Bed (DESIGN.md couplings)
  bed.ankle_x = athlete.ankle_x;
  bed.ankle_y = athlete.ankle_y;
  bed.ankle_vx = athlete.ankle_vx;
  bed.ankle_vy = athlete.ankle_vy;
  bed.phi_foot = athlete.phi_foot;
  bed.w_foot = athlete.w_foot;
  // Bed -> Athlete
  athlete.bed_Rx = bed.bed_Rx;
  athlete.bed_Ry = bed.bed_Ry;
  athlete.bed_MA = bed.bed_MA;
  annotation (experiment(StartTime = 0, StopTime = 1, Interval = 0.005, Tolerance = 1e-8));
end Drop;
