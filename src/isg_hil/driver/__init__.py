"""Driver models (section 4): the conventional PI speed controller, and the rule-based
look-ahead driver (eq. 17, 34-38, 42-53). The driver sits on the plant side: it reads the drive
cycle and the vehicle speed and produces pedal positions; the cycle gives the gear selection."""
