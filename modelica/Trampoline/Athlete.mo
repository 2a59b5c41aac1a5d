within Trampoline;
model Athlete "Planar 9-DOF trampolinist: the equations of motion M(q) q'' + d = f + r + B^T tau (paper Eq. 2, Appendix B)"
  // Same parameters (body values in the record), inputs, outputs and signs as build/Athlete.fmu
  // (fmu/somersault_physics/interface.py). Outputs depend on the state only.
  import Trampoline.Units;
  parameter BodyParameters body "Segment parameters of the body";
  parameter Units.Acceleration g = 9.81 "gravitational acceleration, downward";
  // Initial state (the FMU's <name>_start parameters). Default: standing straight, arms up,
  // ankles 0.068 m above the bed, falling at 6 m/s.
  parameter Units.Position x_hip_start = 0.0 "initial hip x, forward";
  parameter Units.Position y_hip_start = 0.95 "initial hip y, up";
  parameter Units.Angle phi_trunk_start = Trampoline.pi "initial trunk angle from the downward vertical, counter-clockwise";
  parameter Units.Angle phi_thigh_start = 0.0 "initial thigh angle from the downward vertical, counter-clockwise";
  parameter Units.Angle phi_shank_start = 0.0 "initial shank angle from the downward vertical, counter-clockwise";
  parameter Units.Angle phi_foot_start = Trampoline.pi / 2 "initial foot angle from the downward vertical, counter-clockwise";
  parameter Units.Angle phi_upper_arm_start = Trampoline.pi "initial upper arm angle from the downward vertical, counter-clockwise";
  parameter Units.Angle phi_forearm_start = Trampoline.pi "initial forearm angle from the downward vertical, counter-clockwise";
  parameter Units.Angle phi_head_start = Trampoline.pi "initial head angle from the downward vertical, counter-clockwise";
  parameter Units.Velocity vx_hip_start = 0.0 "initial rate of hip x, forward";
  parameter Units.Velocity vy_hip_start = -6.0 "initial rate of hip y, up";
  parameter Units.AngularVelocity w_trunk_start = 0.0 "initial rate of the trunk angle";
  parameter Units.AngularVelocity w_thigh_start = 0.0 "initial rate of the thigh angle";
  parameter Units.AngularVelocity w_shank_start = 0.0 "initial rate of the shank angle";
  parameter Units.AngularVelocity w_foot_start = 0.0 "initial rate of the foot angle";
  parameter Units.AngularVelocity w_upper_arm_start = 0.0 "initial rate of the upper arm angle";
  parameter Units.AngularVelocity w_forearm_start = 0.0 "initial rate of the forearm angle";
  parameter Units.AngularVelocity w_head_start = 0.0 "initial rate of the head angle";

  input Units.Torque tau_hip(start = 0) "hip torque (trunk-thigh), counter-clockwise on the distal segment";
  input Units.Torque tau_knee(start = 0) "knee torque (thigh-shank), counter-clockwise on the distal segment";
  input Units.Torque tau_ankle(start = 0) "ankle torque (shank-foot), counter-clockwise on the distal segment";
  input Units.Torque tau_shoulder(start = 0) "shoulder torque (trunk-upper arm), counter-clockwise on the distal segment";
  input Units.Torque tau_elbow(start = 0) "elbow torque (upper arm-forearm), counter-clockwise on the distal segment";
  input Units.Torque tau_neck(start = 0) "neck torque (trunk-head), counter-clockwise on the distal segment";
  input Units.Force bed_Rx(start = 0) "bed reaction on the ankle, x (forward)";
  input Units.Force bed_Ry(start = 0) "bed reaction on the ankle, y (up)";
  input Units.Torque bed_MA(start = 0) "bed moment on the foot, counter-clockwise";

  output Units.Position x_hip(start = x_hip_start, fixed = true) "hip x, forward";
  output Units.Position y_hip(start = y_hip_start, fixed = true) "hip y, up";
  output Units.Angle phi_trunk(start = phi_trunk_start, fixed = true) "trunk angle from the downward vertical, counter-clockwise (paper phi1)";
  output Units.Angle phi_thigh(start = phi_thigh_start, fixed = true) "thigh angle from the downward vertical, counter-clockwise (paper phi2)";
  output Units.Angle phi_shank(start = phi_shank_start, fixed = true) "shank angle from the downward vertical, counter-clockwise (paper phi3)";
  output Units.Angle phi_foot(start = phi_foot_start, fixed = true) "foot angle from the downward vertical, counter-clockwise (paper phi4)";
  output Units.Angle phi_upper_arm(start = phi_upper_arm_start, fixed = true) "upper arm angle from the downward vertical, counter-clockwise (paper phi5)";
  output Units.Angle phi_forearm(start = phi_forearm_start, fixed = true) "forearm angle from the downward vertical, counter-clockwise (paper phi6)";
  output Units.Angle phi_head(start = phi_head_start, fixed = true) "head angle from the downward vertical, counter-clockwise (paper phi7)";
  output Units.Velocity vx_hip(start = vx_hip_start, fixed = true) "rate of hip x, forward";
  output Units.Velocity vy_hip(start = vy_hip_start, fixed = true) "rate of hip y, up";
  output Units.AngularVelocity w_trunk(start = w_trunk_start, fixed = true) "rate of the trunk angle";
  output Units.AngularVelocity w_thigh(start = w_thigh_start, fixed = true) "rate of the thigh angle";
  output Units.AngularVelocity w_shank(start = w_shank_start, fixed = true) "rate of the shank angle";
  output Units.AngularVelocity w_foot(start = w_foot_start, fixed = true) "rate of the foot angle";
  output Units.AngularVelocity w_upper_arm(start = w_upper_arm_start, fixed = true) "rate of the upper arm angle";
  output Units.AngularVelocity w_forearm(start = w_forearm_start, fixed = true) "rate of the forearm angle";
  output Units.AngularVelocity w_head(start = w_head_start, fixed = true) "rate of the head angle";
  output Units.Position ankle_x "ankle joint x";
  output Units.Position ankle_y "ankle joint y";
  output Units.Velocity ankle_vx "ankle joint velocity x";
  output Units.Velocity ankle_vy "ankle joint velocity y";
  output Units.Position com_x "whole-body centre of mass x";
  output Units.Position com_y "whole-body centre of mass y";
  output Units.AngularMomentum angular_momentum "angular momentum about the centre of mass, counter-clockwise";
  output Units.Energy energy "kinetic plus gravitational potential energy (y = 0 at the bed)";

  // Constant arrays of the compact form (DESIGN.md): every centre of mass is
  // C_i = H + sum_j L[i, j] e(phi_j); mu = L^T m and K = L^T diag(m) L + diag(J) are the paper's
  // m'_j, J'_j and coupling coefficients of Appendix B.
  final parameter Units.Mass m[7] = {body.trunk_mass, body.thigh_mass, body.shank_mass, body.foot_mass, body.upper_arm_mass, body.forearm_mass, body.head_mass} "segment masses m1..m7";
  final parameter Units.MomentOfInertia J[7] = {body.trunk_inertia, body.thigh_inertia, body.shank_inertia, body.foot_inertia, body.upper_arm_inertia, body.forearm_inertia, body.head_inertia} "segment moments of inertia about their centres of mass Jc1..Jc7";
  final parameter Units.Mass m_total = sum(m) "total mass m";
  final parameter Units.Length L[7, 7] = [
    body.trunk_com, 0, 0, 0, 0, 0, 0;
    0, body.thigh_com, 0, 0, 0, 0, 0;
    0, body.thigh_length, body.shank_com, 0, 0, 0, 0;
    0, body.thigh_length, body.shank_length, body.foot_com, 0, 0, 0;
    body.trunk_shoulder, 0, 0, 0, body.upper_arm_com, 0, 0;
    body.trunk_shoulder, 0, 0, 0, body.upper_arm_length, body.forearm_com, 0;
    body.trunk_neck, 0, 0, 0, 0, 0, body.head_com] "lever matrix: row i holds the levers of segment i's centre of mass along e(phi_j)";
  final parameter Units.FirstMoment mu[7] = transpose(L) * m "first moments mu = L^T m (paper m'_1..m'_7, Appendix B)";
  final parameter Units.MomentOfInertia K[7, 7] = transpose(L) * diagonal(m) * L + diagonal(J) "coupling inertias K = L^T diag(m) L + diag(J) (paper J'_j and m'_j l terms, Appendix B)";
  // Control input distribution (paper Eq. B.2d with the signs of DESIGN.md): column j has +1 in the
  // distal angle's row and -1 in the proximal angle's row.
  final parameter Real BT[9, 6] = [
    0, 0, 0, 0, 0, 0;
    0, 0, 0, 0, 0, 0;
    -1, 0, 0, -1, 0, -1;
    1, -1, 0, 0, 0, 0;
    0, 1, -1, 0, 0, 0;
    0, 0, 1, 0, 0, 0;
    0, 0, 0, 1, -1, 0;
    0, 0, 0, 0, 1, 0;
    0, 0, 0, 0, 0, 1] "joint torque distribution B^T (paper Eq. B.2d)";

  Units.Angle phi[7] "segment angles phi1..phi7";
  Units.AngularVelocity w[7] "segment angular rates";
  Real qd[9] "generalized velocities q' [m/s, m/s, rad/s x 7]";
  Real qdd[9] "generalized accelerations q'' [m/s2, m/s2, rad/s2 x 7]";
  Real C[7] "cos(phi)";
  Real S[7] "sin(phi)";
  Real Mq[9, 9] "generalized mass matrix M(q) (paper Eq. B.1) [kg, kg.m, kg.m2]";
  Real d[9] "centrifugal generalized forces d(q, q') (paper Eq. B.2a) [N, N.m]";
  Real f[9] "gravitational generalized forces f(q) (paper Eq. B.2b) [N, N.m]";
  Real r[9] "generalized forces of the bed reaction (paper Eq. B.2c) [N, N.m]";
  Units.Torque tau[6] "joint torques {hip, knee, ankle, shoulder, elbow, neck}";
equation
  phi = {phi_trunk, phi_thigh, phi_shank, phi_foot, phi_upper_arm, phi_forearm, phi_head};
  w = {w_trunk, w_thigh, w_shank, w_foot, w_upper_arm, w_forearm, w_head};
  qd = {vx_hip, vy_hip, w_trunk, w_thigh, w_shank, w_foot, w_upper_arm, w_forearm, w_head};
  tau = {tau_hip, tau_knee, tau_ankle, tau_shoulder, tau_elbow, tau_neck};
  C = cos(phi);
  S = sin(phi);
  // Kinematics: q' is the state derivative.
  der(x_hip) = vx_hip;
  der(y_hip) = vy_hip;
  der(phi_trunk) = w_trunk;
  der(phi_thigh) = w_thigh;
  der(phi_shank) = w_shank;
  der(phi_foot) = w_foot;
  der(phi_upper_arm) = w_upper_arm;
  der(phi_forearm) = w_forearm;
  der(phi_head) = w_head;
  // Mass matrix (paper Eq. B.1): M = [[m I2, [mu cos phi; mu sin phi]], [sym, K_jk cos(phi_j - phi_k)]],
  // with cos(phi_j - phi_k) = cos phi_j cos phi_k + sin phi_j sin phi_k.
  Mq[1:2, 1:2] = [m_total, 0; 0, m_total];
  Mq[1, 3:9] = mu .* C;
  Mq[2, 3:9] = mu .* S;
  Mq[3:9, 1] = mu .* C;
  Mq[3:9, 2] = mu .* S;
  Mq[3:9, 3:9] = diagonal(C) * K * diagonal(C) + diagonal(S) * K * diagonal(S);
  // Centrifugal forces (paper Eq. B.2a), with sin(phi_j - phi_k) = sin phi_j cos phi_k - cos phi_j sin phi_k.
  d[1] = -(mu .* S) * (w .* w);
  d[2] = (mu .* C) * (w .* w);
  d[3:9] = (diagonal(S) * K * diagonal(C) - diagonal(C) * K * diagonal(S)) * (w .* w);
  // Gravity (paper Eq. B.2b).
  f[1] = 0;
  f[2] = -m_total * g;
  f[3:9] = -g * (mu .* S);
  // Bed reaction at the ankle A = H + l2 e2 + l3 e3 (paper Eq. B.2c): r = J_A^T {Rx, Ry} + MA on the phi_foot row.
  r = {bed_Rx, bed_Ry, 0, body.thigh_length * (bed_Rx * C[2] + bed_Ry * S[2]), body.shank_length * (bed_Rx * C[3] + bed_Ry * S[3]), bed_MA, 0, 0, 0};
  // Equations of motion (paper Eq. 2, solved for q'' as in Eq. 8): a 9x9 linear system.
  Mq * qdd = f + r + BT * tau - d;
  der(vx_hip) = qdd[1];
  der(vy_hip) = qdd[2];
  der(w_trunk) = qdd[3];
  der(w_thigh) = qdd[4];
  der(w_shank) = qdd[5];
  der(w_foot) = qdd[6];
  der(w_upper_arm) = qdd[7];
  der(w_forearm) = qdd[8];
  der(w_head) = qdd[9];
  // Outputs.
  ankle_x = x_hip + body.thigh_length * S[2] + body.shank_length * S[3];
  ankle_y = y_hip - body.thigh_length * C[2] - body.shank_length * C[3];
  ankle_vx = vx_hip + body.thigh_length * C[2] * w_thigh + body.shank_length * C[3] * w_shank;
  ankle_vy = vy_hip + body.thigh_length * S[2] * w_thigh + body.shank_length * S[3] * w_shank;
  com_x = x_hip + mu * S / m_total;
  com_y = y_hip - mu * C / m_total;
  // H_C = sum_i m_i (rc_i x vc_i) - m (rho x rho') + sum_i J_i w_i, with rc = L e(phi) the centres
  // relative to the hip and rho = (mu . e(phi)) / m the centre of mass relative to the hip.
  angular_momentum = m * ((L * S) .* (L * (S .* w)) + (L * C) .* (L * (C .* w))) - ((mu * S) * (mu * (S .* w)) + (mu * C) * (mu * (C .* w))) / m_total + J * w;
  energy = 0.5 * qd * (Mq * qd) + m_total * g * com_y;
end Athlete;
