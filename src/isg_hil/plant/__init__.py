"""The powertrain plant, equations 1-8: engine+ISG inertia, Karnopp clutch, 5-speed gearbox and
final drive, vehicle with road load and friction brakes, battery state of charge. Functions over
a parameter record `p` and the plant side's state record `s` (`records`)."""
