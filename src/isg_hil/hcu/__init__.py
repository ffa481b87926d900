"""The HCU strategy (sections 2.4 and 3): pedal interpretation, torque split eq. 9-12,
regenerative braking REG1/REG2/REG3, stop-start, gear and clutch requests. Pure: it sees the car
only as a status record (the fields of `signals.VehicleStatus`) and answers in a commands record
(`signals.HcuCommands`)."""
