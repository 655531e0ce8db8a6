% Workshop 4 parameters (written for ev3drive's tests in the style of the next workshop's
% script: the lab's values, then the state-space extras ev3drive does not use)
clear; clc

Ts = 0.005;                      % s
SqWaveFreq = 1/6; Vm = 30;
Km = 6.95; Tm = 0.095;           % identified in workshop 3
Km0 = Km; Tm0 = Tm;
To = 0.02;
ThDotRef = 210;
Kc = 4;

% body on a 45 degree ramp
g = 9.81;                        % m/s^2
r = 0.028;                       % wheel radius (m)
theta_ramp = 45;                 % deg
Fg = 0.9*g*sind(theta_ramp);     % N along the ramp
Fn = 0.9*g*cosd(theta_ramp);
initcond = [0; -0.05; 0; 0];     % initial state [x; theta; xdot; thetadot]
K = [-1.2 -0.3 ...
     -25 -2.1];                  % state feedback
wn = sqrt(Kc*Km/Tm);

% the feedback controller in the s-domain idiom
s = tf('s');
C = (Tm0*s + 1)*s/(Km0*(To*s + 1)^2);
Cd = c2d(C, Ts, 'tustin');
[numCOLd, denCOLd] = tfdata(Cd, 'v');

if exist('logs', 'dir')
    addpath('logs');
end
sim('Robot_model_ws4');
