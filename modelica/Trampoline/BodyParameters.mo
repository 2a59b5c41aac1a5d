within Trampoline;
record BodyParameters "Segment parameters of the body (values of data/bodies/default.json: de Leva 1996, male, 75 kg, 1.78 m)"
  // Segment order of the paper's angles phi1..phi7: trunk, thigh, shank, foot, upper arm, forearm
  // with hand, head with neck; legs and arms are both sides together. com is measured from the
  // segment's proximal joint (hip, hip, knee, ankle, shoulder, elbow, neck), inertia is about the
  // segment's centre of mass. Names are those of the Athlete FMU's parameters.
  parameter Units.Mass trunk_mass = 32.595 "trunk: mass";
  parameter Units.MomentOfInertia trunk_inertia = 1.16119 "trunk: moment of inertia about the centre of mass";
  parameter Units.Length trunk_com = 0.299895 "trunk: distance from the hip to the centre of mass (paper c1)";
  parameter Units.Length trunk_shoulder = 0.527048 "trunk: distance from the hip to the shoulder joint (paper ls)";
  parameter Units.Length trunk_neck = 0.616814 "trunk: distance from the hip to the neck joint (paper l1)";
  parameter Units.Mass thigh_mass = 21.24 "thighs (both): mass";
  parameter Units.MomentOfInertia thigh_inertia = 0.428376 "thighs (both): moment of inertia about the centre of mass";
  parameter Units.Length thigh_com = 0.176764 "thighs (both): distance from the hip to the centre of mass (paper c2)";
  parameter Units.Length thigh_length = 0.431658 "thighs (both): distance from the hip to the knee (paper l2)";
  parameter Units.Mass shank_mass = 6.495 "shanks (both): mass";
  parameter Units.MomentOfInertia shank_inertia = 0.0796506 "shanks (both): moment of inertia about the centre of mass";
  parameter Units.Length shank_com = 0.197847 "shanks (both): distance from the knee to the centre of mass (paper c3)";
  parameter Units.Length shank_length = 0.450163 "shanks (both): distance from the knee to the ankle (paper l3)";
  parameter Units.Mass foot_mass = 2.055 "feet (both): mass";
  parameter Units.MomentOfInertia foot_inertia = 0.00858939 "feet (both): moment of inertia about the centre of mass";
  parameter Units.Length foot_com = 0.0663662 "feet (both): distance from the ankle to the centre of mass (paper c4)";
  parameter Units.Mass upper_arm_mass = 4.065 "upper arms (both): mass";
  parameter Units.MomentOfInertia upper_arm_inertia = 0.0243995 "upper arms (both): moment of inertia about the centre of mass";
  parameter Units.Length upper_arm_com = 0.16624 "upper arms (both): distance from the shoulder to the centre of mass (paper c5)";
  parameter Units.Length upper_arm_length = 0.28801 "upper arms (both): distance from the shoulder to the elbow (paper l5)";
  parameter Units.Mass forearm_mass = 3.345 "forearms with hands (both): mass";
  parameter Units.MomentOfInertia forearm_inertia = 0.0465893 "forearms with hands (both): moment of inertia about the centre of mass";
  parameter Units.Length forearm_com = 0.1856 "forearms with hands (both): distance from the elbow to the centre of mass (paper c6)";
  parameter Units.Mass head_mass = 5.205 "head with neck: mass";
  parameter Units.MomentOfInertia head_inertia = 0.0318522 "head with neck: moment of inertia about the centre of mass";
  parameter Units.Length head_com = 0.124121 "head with neck: distance from the neck joint to the centre of mass (paper c7)";
end BodyParameters;
