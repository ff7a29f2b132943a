"""``autarep bench`` (``run``): the performance figures, each beside its floor or its peer,
measured in one run, and their text (``report``). The cells by kind: ``speed`` (a control step,
the plant, the CLI, the sweep), ``period_budget`` (where one period's µs go), ``realtime`` (the
loop's jitter, the live loop behind each UI, a moving reference over the emulator),
``browser`` (the live loop behind the dashboard in headless Chromium), ``links``
(the serial bridge over a pty, the CAN bus), ``stops`` (travel under a held torque and in each
stop), ``lost_frames`` (lost frames and a loaded host), ``firmware`` (the C core, the boards'
closed loops, memory) and ``collision`` (detection delay and false alarms)."""
