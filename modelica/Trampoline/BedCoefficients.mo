within Trampoline;
record BedCoefficients "Bed law coefficients (values of data/bed/paper.json: the paper's Appendix A, Eqs. A.1 and A.2)"
  // The paper gives the rotational stiffness as (22 dy - 0.2) N.m per degree; here it is per radian
  // (times 180/pi), as in DESIGN.md and data/bed/paper.json.
  parameter Units.QuadraticSpringConstant ky2 = 6230.0 "vertical stiffness, quadratic term (Eq. A.1)";
  parameter Units.TranslationalSpringConstant ky1 = 1530.0 "vertical stiffness, linear term (Eq. A.1)";
  parameter Units.QuadraticDampingConstant cy2 = 178.0 "vertical damping, quadratic term (Eq. A.2)";
  parameter Units.LinearDampingGrowth cy1 = 43.5 "vertical damping, linear term (Eq. A.2)";
  parameter Units.TranslationalSpringConstant kx = 240.0 "horizontal stiffness (Eq. A.1)";
  parameter Units.TranslationalDampingConstant cx = 660.0 "horizontal damping (Eq. A.2)";
  parameter Units.RotationalStiffnessGrowth ktheta_slope = 1260.5071492878112 "rotational stiffness per metre of deflection (Eq. A.1: 22 N.m/(deg.m))";
  parameter Units.RotationalSpringConstant ktheta_offset = -11.459155902616464 "rotational stiffness at zero deflection (Eq. A.1: -0.2 N.m/deg)";
  parameter Units.RotationalDampingConstant c_theta = 1.2 "rotational damping (Eq. A.2)";
  parameter Units.Position surface_y = 0.0 "rest level of the bed";
end BedCoefficients;
