within Trampoline;
model Bed "Weightless trampoline bed (paper Eq. 1 and Appendix A, Eqs. A.1-A.2, with the signs of DESIGN.md)"
  // Same parameters (in the record), inputs and outputs as build/Bed.fmu. In contact while the
  // ankle is below the bed's rest level; the outputs depend directly on the inputs.
  import Trampoline.Units;
  parameter BedCoefficients coef "Bed law coefficients";
  input Units.Position ankle_x "ankle joint x";
  input Units.Position ankle_y "ankle joint y";
  input Units.Velocity ankle_vx "ankle joint velocity x";
  input Units.Velocity ankle_vy "ankle joint velocity y";
  input Units.Angle phi_foot "foot angle from the downward vertical, counter-clockwise";
  input Units.AngularVelocity w_foot "foot angular rate";
  output Units.Force bed_Rx "bed reaction on the ankle, x (forward)";
  output Units.Force bed_Ry "bed reaction on the ankle, y (up), never negative";
  output Units.Torque bed_MA "bed moment on the foot, counter-clockwise";
  output Boolean in_contact "true while the ankle is below the bed's rest level";
  output Units.Position deflection "vertical bed deflection surface_y - ankle_y in contact, else 0";
  discrete Units.Position touchdown_x(start = 0, fixed = true) "ankle x at first contact, held from touchdown until lift-off (not used out of contact)";
  Units.Angle theta4 "foot angle to the horizontal pi/2 - phi_foot, wrapped to (-pi, pi] (paper theta4)";
  Units.RotationalSpringConstant k_theta "rotational stiffness at the current deflection, never negative (Eq. A.1)";
  Units.Force Ry_law "vertical force of Eqs. A.1-A.2 before the canvas clamp";
equation
  in_contact = ankle_y < coef.surface_y;
  // The touchdown point: the ankle x at the instant of first contact, held until the next one.
  when in_contact then
    touchdown_x = ankle_x;
  end when;
  deflection = if in_contact then coef.surface_y - ankle_y else 0;
  theta4 = Functions.wrapAngle(Trampoline.pi / 2 - phi_foot);
  k_theta = max(0, coef.ktheta_slope * deflection + coef.ktheta_offset);
  // Eq. 1 with Eqs. A.1-A.2: Ry = ky2 dy^2 + ky1 dy + (cy2 dy^2 + cy1 dy) dy', dy' = -vy_ankle.
  Ry_law = coef.ky2 * deflection ^ 2 + coef.ky1 * deflection + (coef.cy2 * deflection ^ 2 + coef.cy1 * deflection) * (-ankle_vy);
  // The canvas cannot pull: Ry >= 0. Out of contact all three reactions are zero.
  bed_Ry = if in_contact then max(0, Ry_law) else 0;
  bed_Rx = if in_contact then -(coef.kx * (ankle_x - touchdown_x) + coef.cx * ankle_vx) else 0;
  bed_MA = if in_contact then k_theta * theta4 + coef.c_theta * (-w_foot) else 0;
end Bed;
