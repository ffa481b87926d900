"""The HCU's diagnostics: DTC monitors, fault memory, UDS server over ISO-TP, and a tester."""
