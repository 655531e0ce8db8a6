% Robot_model_param.m -- parameters of the ELEN90055 Workshop 3 Simulink model
% (Robot_model.slx), written from the handout and the lab's public script for ev3drive:
%   ev3drive simulate --params examples/Robot_model_param.m
% ev3drive reads the numeric assignments below and never executes the file; the tf/c2d/tfdata
% lines are what ev3drive computes itself (Tustin C_OL from Km0, Tm0, To at Ts).
clear all; close all;

% sampling
Ts = 0.005;            % sensor and control sampling period (s)

% identification test (SW1=down, SW2=up, SW3=down, SW4=up, SW5=down)
SqWaveFreq = 1/6;      % square-wave test signal and reference repetition (Hz)
Vm = 30;               % test voltage magnitude (% of full supply)

% the green model block G(s) = Km/(s(Tm s+1)): adjust by trial and error (handout 2.2)
Km = 7;                % deg/(s %), starting guess
Tm = 0.4;              % s, starting guess

% open-loop control (handout 3.1): C_OL(s) = s(Tm0 s+1)/(Km0 (To s+1)^2)
Km0 = 6.95;            % nominal Km (deg/(s %))
Tm0 = 0.095;           % nominal Tm (s)
To = 0.02;             % roll-off time constant (s)
COL = tf([Tm0 1 0], Km0*[To*To 2*To 1]);
COLdisc = c2d(COL, Ts, 'tustin');
[COLnum, COLden] = tfdata(COLdisc, 'v');

% references and feedback control (handout 3.2)
ThDotRef = 210;        % speed of the triangle-wave angle reference (deg/s), 7 x 30
Kc = 4;                % proportional feedback gain (%/deg)
