%% Robot_model_param.m -- 2020-style lab script (written for ev3drive's tests in the style of
%% the lab's 2020 script, shared/reference.md section 1: values first, then a plotting loop)
clear all; close all; clc;

% sampling and test signal
Ts = 0.005;            % sensor and control sampling period (s)
SqWaveFreq = 1/6;      % test signal frequency (Hz)
Vm = 30;               % test voltage magnitude (% of supply)

% green model block G(s) = Km/(s(Tm s+1)), starting guesses
Km = 7;                % deg/(s %)
Tm = 0.4;              % s

% open-loop controller: nominal values fitted to the 2020 model
Km0 = 14.7; Tm0 = 0.028;
To = 2*Ts + 0.01;      % roll-off time constant (s)
COL = tf([Tm0 1 0], Km0*[To*To 2*To 1]);
COLdisc = c2d(COL, Ts, 'tustin');
[COLnum, COLden] = tfdata(COLdisc, 'v');

% reference and feedback
ThDotRef = 210; Kc = 4;

%% how the gain shapes the response
figure(1); clf; hold on; grid on;
for i = 0:3
    Kmm = Km*2^i;
    G = tf(Kmm, [Tm 1 0]);
    step(feedback(Kc*G, 1), 2);
end
legend('Km', '2 Km', '4 Km', '8 Km');
xlabel('time (s)'); ylabel('angle (deg)');
open_system('Robot_model')
