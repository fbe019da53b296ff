within ;
model Unicycle
  "Kinematic unicycle (paper eq. 1): the controller's own prediction model, integrated exactly"
  parameter Real x0(unit = "m") = 0 "initial x position";
  parameter Real y0(unit = "m") = 0 "initial y position";
  parameter Real theta0(unit = "rad") = 0 "initial heading";
  input Real v_d(unit = "m/s", start = 0) "commanded linear speed v";
  input Real omega_d(unit = "rad/s", start = 0) "commanded angular speed omega";
  output Real x(unit = "m", start = x0, fixed = true) "x position";
  output Real y(unit = "m", start = y0, fixed = true) "y position";
  output Real theta(unit = "rad", start = theta0, fixed = true) "heading, never wrapped";
equation
  der(x) = v_d * cos(theta);
  der(y) = v_d * sin(theta);
  der(theta) = omega_d;
end Unicycle;
