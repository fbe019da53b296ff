within ;
model DiffDriveRobot
  "Multibody differential-drive robot (paper eq. 26) with two PI wheel-speed controllers"

  block WheelSpeedPI "PI controller turning a wheel-speed error into a motor moment"
    parameter Real Kp(unit = "N.m.s/rad") = 0.05 "proportional gain";
    parameter Real Ki(unit = "N.m/rad") = 0.5 "integral gain";
    input Real e(unit = "rad/s") "wheel-speed error";
    output Real M(unit = "N.m") "motor moment";
    Real q(unit = "rad", start = 0, fixed = true) "integral of the error";
  equation
    der(q) = e;
    M = Kp * e + Ki * q;
  end WheelSpeedPI;

  parameter Real x0(unit = "m") = 0 "initial x position";
  parameter Real y0(unit = "m") = 0 "initial y position";
  parameter Real theta0(unit = "rad") = 0 "initial heading";
  // constants of paper section 5.2
  parameter Real m_c(unit = "kg") = 1.73 "chassis mass";
  parameter Real m_r(unit = "kg") = 0.0368 "mass of one wheel";
  parameter Real r_kin(unit = "m") = 0.12 "kinematic radius (half the wheel distance)";
  parameter Real r_w(unit = "m") = 0.035 "wheel radius";
  parameter Real I_c(unit = "kg.m2") = 0.01814878 "chassis moment of inertia";
  parameter Real I_x(unit = "kg.m2") = 2.254e-5 "wheel moment of inertia about its axle";
  parameter Real I(unit = "kg.m2") = 1.1466e-5 "wheel moment of inertia about the other principal axis";
  parameter Real Kp(unit = "N.m.s/rad") = 0.05 "PI proportional gain (both wheels)";
  parameter Real Ki(unit = "N.m/rad") = 0.5 "PI integral gain (both wheels)";
  final parameter Real d1 = I_c * r_w / (2 * r_kin) + I_x * r_kin / r_w + r_kin * r_w * m_r + I * r_w / r_kin;
  final parameter Real d2 = r_kin / r_w;
  final parameter Real d3 = (r_w / 2) * (m_c + 2 * m_r + 2 / r_w ^ 2 * I_x);
  final parameter Real d4 = 1 / r_w;

  input Real v_d(unit = "m/s", start = 0) "commanded linear speed v";
  input Real omega_d(unit = "rad/s", start = 0) "commanded angular speed omega";
  output Real x(unit = "m", start = x0, fixed = true) "chassis x position";
  output Real y(unit = "m", start = y0, fixed = true) "chassis y position";
  output Real theta(unit = "rad", start = theta0, fixed = true) "chassis heading, never wrapped";

  Real phi_l(unit = "rad", start = 0, fixed = true) "left wheel angle";
  Real phi_r(unit = "rad", start = 0, fixed = true) "right wheel angle";
  Real omega_l(unit = "rad/s", start = 0, fixed = true) "left wheel speed";
  Real omega_r(unit = "rad/s", start = 0, fixed = true) "right wheel speed";
  Real omega_l_d(unit = "rad/s") "desired left wheel speed";
  Real omega_r_d(unit = "rad/s") "desired right wheel speed";
  Real v_c(unit = "m/s") "chassis speed along its x axis";
  WheelSpeedPI pi_l(Kp = Kp, Ki = Ki) "left wheel-speed controller";
  WheelSpeedPI pi_r(Kp = Kp, Ki = Ki) "right wheel-speed controller";
equation
  // commanded (v, omega) -> wheel speeds (paper section 5.2)
  omega_l_d = (v_d - r_kin * omega_d) / r_w;
  omega_r_d = (v_d + r_kin * omega_d) / r_w;
  pi_l.e = omega_l_d - omega_l;
  pi_r.e = omega_r_d - omega_r;
  // eq. 26
  der(phi_l) = omega_l;
  der(phi_r) = omega_r;
  der(omega_l) = ((d1 * d4 + d2 * d3) * pi_l.M + (d1 * d4 - d2 * d3) * pi_r.M) / (2 * d1 * d3);
  der(omega_r) = ((d1 * d4 - d2 * d3) * pi_l.M + (d1 * d4 + d2 * d3) * pi_r.M) / (2 * d1 * d3);
  der(theta) = (omega_r - omega_l) * r_w / (2 * r_kin);
  // the paper prints (omega_r - omega_l); the chassis speed is the mean wheel rim speed
  v_c = (omega_r + omega_l) * r_w / 2;
  der(x) = v_c * cos(theta);
  der(y) = v_c * sin(theta);
end DiffDriveRobot;
