within Trampoline.Examples;
model BedCycle "The bed alone, driven by a prescribed ankle path: one landing and one take-off in 1 s"
  // The ankle starts 0.1 m above the rest level, dips to depth below it at t = 0.5 s and comes
  // back up, moving forward at vx, while the foot rocks about the horizontal. Contact lasts from
  // t = asin(0.1 / (depth + 0.1)) / pi to 1 s minus that; the touchdown point is the ankle x then.
  import Trampoline.Units;
  parameter Units.Position depth = 0.3 "largest deflection of the prescribed path";
  parameter Units.Velocity vx = 0.5 "forward ankle speed";
  Trampoline.Bed bed "The bed law";
equation
  bed.ankle_x = -0.1 + vx * time;
  bed.ankle_vx = vx;
  bed.ankle_y = 0.1 - (depth + 0.1) * sin(Trampoline.pi * time);
  bed.ankle_vy = -(depth + 0.1) * Trampoline.pi * cos(Trampoline.pi * time);
  bed.phi_foot = Trampoline.pi / 2 + 0.2 * sin(6 * time);
  bed.w_foot = 1.2 * cos(6 * time);
  annotation (experiment(StartTime = 0, StopTime = 1, Interval = 0.005, Tolerance = 1e-8));
end BedCycle;
