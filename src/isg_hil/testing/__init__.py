"""The bus-level test harness for an HCU: scenarios, the fault injector, the plant bench process,
the decoded bus view and the pytest plugin that ties them together (`harness/` holds the tests)."""
