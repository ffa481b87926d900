"""Plant-side ECUs: each turns the HCU's latest commands and the plant state into actuator
inputs, and keeps what it reports in the status frames. Functions over the parameter record `p`,
the plant side's state `s` and the commands record `c` (`records`)."""
