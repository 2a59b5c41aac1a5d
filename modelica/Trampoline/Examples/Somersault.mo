within Trampoline.Examples;
model Somersault "Coupled back somersault in pike: take-off, flight driven by a hip torque table, landing on the bed"
  // Starts just after take-off (ankles 8 mm above the bed, hip rising at 7 m/s, the straight body
  // turning backwards at 3.7 rad/s). The joint torques are the table's torques plus posture
  // spring-dampers about the initial (straight) posture, as in Drop. The table pikes the hips
  // (450 N.m from 0.35 s to 0.85 s) so the body turns faster, and lets the springs open it again
  // before landing; the athlete lands at about 1.435 s with the trunk about 11 degrees short of a
  // full turn and sinks into the bed until the end of the experiment.
  import Trampoline.Units;
  parameter Units.RotationalSpringConstant k_joint[6] = {300, 1500, 200, 300, 100, 200} "posture stiffnesses {hip, knee, ankle, shoulder, elbow, neck}";
  parameter Units.RotationalDampingConstant c_joint[6] = {20, 60, 3, 10, 3, 5} "posture dampings {hip, knee, ankle, shoulder, elbow, neck}";
  Trampoline.Athlete athlete(
    y_hip_start = 0.89,
    vy_hip_start = 7.0,
    w_trunk_start = 3.7,
    w_thigh_start = 3.7,
    w_shank_start = 3.7,
    w_foot_start = 3.7,
    w_upper_arm_start = 3.7,
    w_forearm_start = 3.7,
    w_head_start = 3.7) "The 9-DOF trampolinist, at take-off";
  Trampoline.Bed bed "The trampoline bed, coefficients of the paper";
  Trampoline.TorqueTable torques(table = [
    0.00, 0, 0, 0, 0, 0, 0;
    0.15, 0, 0, 0, 0, 0, 0;
    0.35, 450, 0, 0, 0, 0, 0;
    0.85, 450, 0, 0, 0, 0, 0;
    1.05, 0, 0, 0, 0, 0, 0;
    2.00, 0, 0, 0, 0, 0, 0]) "Feed-forward joint torques {hip, knee, ankle, shoulder, elbow, neck}";
  Units.Angle theta[6] "joint angles phi_distal - phi_proximal {hip, knee, ankle, shoulder, elbow, neck}";
  Units.AngularVelocity theta_rate[6] "joint angular rates";
protected
  final parameter Real B[6, 7] = transpose(athlete.BT[3:9, :]) "joint angles from segment angles, theta = B phi";
  final parameter Units.Angle theta0[6] = B * {athlete.phi_trunk_start, athlete.phi_thigh_start, athlete.phi_shank_start, athlete.phi_foot_start, athlete.phi_upper_arm_start, athlete.phi_forearm_start, athlete.phi_head_start} "joint angles held by the posture springs";
equation
  theta = B * athlete.phi;
  theta_rate = B * athlete.w;
  {athlete.tau_hip, athlete.tau_knee, athlete.tau_ankle, athlete.tau_shoulder, athlete.tau_elbow, athlete.tau_neck} = {torques.tau_hip, torques.tau_knee, torques.tau_ankle, torques.tau_shoulder, torques.tau_elbow, torques.tau_neck} - k_joint .* (theta - theta0) - c_joint .* theta_rate;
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
  annotation (experiment(StartTime = 0, StopTime = 1.7, Interval = 0.005, Tolerance = 1e-8));
end Somersault;
