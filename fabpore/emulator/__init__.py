"""A virtual Marlin 2.1 printer: a firmware model behind a pyserial URL and a pty.

Nothing in the pipeline imports this package; tests, CI and users without a printer reach it
through ``serial.serial_for_url("marlinsim://?…")`` (after ``import fabpore``) or
``fabpore emulate --pty``.

Layers (each pure until the last)::

    firmware.Firmware   bytes in at time t → timed reply lines out (no I/O, no clock)
    link.Session        + the wire both ways (baud, latency), driven by a caller's clock
    protocol_marlinsim  pyserial port: virtual or real clock, blocking reads
    pty                 the same session served on a pseudo-terminal, real clock

Options (URL query, e.g. ``marlinsim://?baud=0&noise_in=0.01&seed=3``; the same as
``fabpore emulate`` flags)::

    option           meaning                                                          default
    clock            virtual (simulated time, as fast as the CPU) or real             virtual
    baud             link speed, 8N1 (10 bits a byte); 0 = no wire limit              250000
    latency          one-way delay in seconds added to each direction                 0
    bufsize          command slots (Marlin BUFSIZE)                                   4
    rx               RX buffer bytes (holds rx-1 while the ring is full; the rest     128
                     is dropped)
    planner          planner blocks (holds planner-1 moves)                           16
    advanced_ok      1 = "ok N<n> P<p> B<b>" (ADVANCED_OK)                            0
    resend_ok        1 = Marlin 2.1 ("Resend:" then "ok"); 0 = 2.0.9 (no "ok")        1
    noise_in         chance that a received line is corrupted (one bit flipped or     0
                     one byte lost, the EOL included)
    noise_out        chance that a reply line is garbled ("o3" for "ok", a digit      0
                     changed, a byte lost; the newline is kept)
    drop_ok          chance that a reply starting with "ok" is lost                   0
    spurious_resend  chance that a correct numbered line is refused as a checksum     0
                     mismatch (Error:…, Resend:, ok — as for a real corruption)
    busy             chance that a command runs into a busy burst: its ok comes       0
                     busy_time seconds late, with "echo:busy: processing" every 2 s
    busy_time        length of a busy burst, seconds                                  5
    fault            kill@L, thermal@L, disconnect@L, stall@L:S; comma-separated,     none
                     several allowed (fault may also repeat). Each fires when the
                     firmware is about to execute its L-th command: kill prints
                     "Error:Printer halted. kill() called!"; thermal prints
                     "Error:Thermal Runaway, system stopped! Heater_ID: 0" then the
                     kill line; disconnect makes reads/writes raise SerialException;
                     stall freezes the firmware (no replies, no reading) for S s.
    seed             seed of every random choice (each fault has its own stream)      0
    log              file that receives each executed command, one a line, N and      none
                     checksum stripped (written when the port closes)
    boot             seconds from open to "start"; bytes arriving earlier are lost    0
    cmd_time         firmware time to parse and plan one command, seconds             0.0002
    junction_deviation  mm (M205 J); 0 = a CLASSIC_JERK build                         0.013
    arcs             1 = ARC_SUPPORT (G2/G3); 0 = G2/G3 are unknown commands          1
    progress         1 = SET_PROGRESS_MANUALLY (M73 taken); 0 = M73 is unknown        0
    cancel_objects   1 = CANCEL_OBJECTS (M486 T/S/C/P/U; a cancelled object's moves   0
                     hold X, Y, Z and set E without extruding); 0 = M486 is unknown
    prompts          1 = HOST_PROMPT_SUPPORT (M0/M1 ask the host: prompt_begin …)     0
    user_continue    seconds after an M0/M1 starts waiting that its user presses      0
                     Continue; 0 = nobody (M108 or the command's S/P ends it)

Unknown options and bad values are refused, naming the option.
"""

from __future__ import annotations

from fabpore.emulator.options import EmulatorOptions, Fault, from_url

__all__ = ["EmulatorOptions", "Fault", "from_url"]
