#!/usr/bin/env bash
# Proves systemd/pickcell.service, the real unit running `pickcell run`,
# under a real systemd as PID 1, booted in fresh namespaces (pid, mount, net,
# uts, ipc, cgroup) so that the host is not touched: /etc is an overlay,
# /var/lib, /tmp, /run, /dev/shm and /usr/local/bin are tmpfs, and only the
# test's own units are visible.
#
#   run-in-pid1.sh BINARY
#
# BINARY is installed as /usr/local/bin/pickcell. pickcell.service runs as
# shipped (ExecStart= `pickcell run --config /etc/pickcell/pickcell.toml`);
# its drop-in only allows the twin's pty (DeviceAllow=char-pts) and sends
# output to a file (there is no journald). pickcell-camera.service runs the
# digital twin instead of the cameras: it serves the simulated arm on a pty
# at /run/pickcell-hil/arm/dobot and publishes stereo pairs on iceoryx2, in the /tmp both
# units share through JoinsNamespaceOf=. The controller's config, the scene
# and the model are written to /etc/pickcell in the overlay. Checks:
#   1. the unit becomes active only through READY=1 (arm prepared and homed,
#      a frame received over iceoryx2), with its status text;
#   2. kill -9 of the main process: the unit is restarted (NRestarts + 1)
#      and becomes ready again;
#   3. a missed watchdog (SIGSTOP of the main process): systemd notices
#      (Result=watchdog) and restarts the unit;
#   4. it keeps pinging the watchdog: still the same process after
#      WatchdogSec= + 3 s;
#   5. systemctl stop: STOPPING=1, a safe stop and a clean exit
#      (Result=success).
# Needs root, unshare, nsenter, useradd and systemd at /lib/systemd/systemd.
# Prints "N passed, M failed" and exits non-zero if any check failed.
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
hil=/run/pickcell-hil
# The twin's pty, where both units and their "+" commands see it.
arm=$hil/arm/dobot

# The controller's configuration for the twin's cell: the reference scene's
# bin (the defaults), the twin's tray (centre 200,-120; the place height 30 mm
# above the stage at -60), the suction cup, the twin's calibration. A debug
# build perceives slower than the production budgets allow.
write_config() {
    cat > /etc/pickcell/pickcell.toml <<EOF
[arm]
serial = "$arm"
end_effector = "suction"

[calibration]
file = "/tmp/calib.toml"

[service]
state_dir = "/var/lib/pickcell"

[ipc]
service = "pickcell/stereo"

[segment]
model = "/etc/pickcell/segment.onnx"

[place]
x_mm = 200.0
y_mm = -120.0
z_mm = -30.0

[budgets]
stereo_ms = 5000
segment_ms = 5000
cycle_ms = 12000
EOF
}

inside() {
    # PID 1 of the new namespaces: make the world private, then become systemd.
    local bin=$1
    mount --make-rprivate /
    mount -t tmpfs tmpfs /run
    mkdir -p $hil/etc-upper $hil/etc-work $hil/units $hil/bin
    cp "$bin" $hil/bin/pickcell
    # The checkout may lie under a directory masked below (/tmp): take what
    # the unit needs from it first.
    mkdir -p $hil/repo
    cp "$repo/models/segment.onnx" "$repo/config/scenes/ref-10mm.toml" "$repo/config/iceoryx2.toml" \
        "$repo/systemd/pickcell.service" "$repo/systemd/pickcell-camera.service" $hil/repo/
    mount -t overlay overlay -o lowerdir=/etc,upperdir=$hil/etc-upper,workdir=$hil/etc-work /etc
    for dir in /tmp /var/tmp /var/lib /dev/shm /usr/local/bin; do
        mount -t tmpfs tmpfs "$dir"
    done
    install -m 0755 $hil/bin/pickcell /usr/local/bin/pickcell
    useradd --system --user-group --no-create-home --home-dir /var/lib/pickcell pickcell
    : > /etc/machine-id
    umount -R /sys/fs/cgroup
    mount -t cgroup2 cgroup2 /sys/fs/cgroup

    mkdir -p /etc/pickcell $hil/arm
    chown pickcell:pickcell $hil/arm
    write_config
    install -m 0644 $hil/repo/segment.onnx /etc/pickcell/segment.onnx
    install -m 0644 $hil/repo/ref-10mm.toml /etc/pickcell/scene.toml
    # Where iceoryx2 looks for its config when the working directory has none.
    install -D -m 0644 $hil/repo/iceoryx2.toml /etc/iceoryx2/iceoryx2.toml

    cp $hil/repo/pickcell.service $hil/repo/pickcell-camera.service $hil/units/
    # Stand-ins for the targets the units depend on; no host unit is visible.
    for target in sysinit basic shutdown multi-user sockets paths timers local-fs; do
        printf '[Unit]\nDescription=test stand-in for %s.target\n' $target > $hil/units/$target.target
    done
    printf '[Unit]\nDescription=pickcell HIL test\n' > $hil/units/pickcell-hil.target
    mkdir -p $hil/units/pickcell.service.d $hil/units/pickcell-camera.service.d
    # ExecStart= and every hardening setting are the shipped unit's; added
    # are the twin's pty and the output file. serialport opens the arm with
    # TIOCEXCL and a kill -9 (check 2) never clears it: the twin clears it
    # when the killed process's last close reaches it, as the kernel does
    # at the last close of a USB adapter (twin/src/serve.rs, `Clients`).
    cat > $hil/units/pickcell.service.d/hil.conf <<EOF
[Service]
DeviceAllow=char-pts rw
StandardOutput=append:$hil/pickcell.log
StandardError=inherit
EOF
    # The camera unit runs the twin (which never notifies); it counts as
    # started once the twin has printed its pty, so the controller finds
    # the arm and the frame service at its first start ("+": the output file
    # is root's).
    cat > $hil/units/pickcell-camera.service.d/hil.conf <<EOF
[Service]
Type=exec
ExecStart=
ExecStart=/usr/local/bin/pickcell twin --serial-link $arm --scene /etc/pickcell/scene.toml --speed 10 --tool suction-cup --frames pickcell/stereo --calib-out /tmp/calib.toml --events /tmp/twin-events.jsonl
ExecStartPost=+/bin/sh -c 'until grep -q . $hil/pickcell-camera.log; do sleep 0.1; done'
DeviceAllow=/dev/ptmx rw
DeviceAllow=char-pts rw
ReadWritePaths=$hil/arm
StandardOutput=append:$hil/pickcell-camera.log
StandardError=inherit
EOF
    export SYSTEMD_UNIT_PATH=$hil/units
    # Without a terminal systemd's own log goes nowhere; the checks read the
    # units' properties and the services' output files instead.
    exec /lib/systemd/systemd --system --unit=pickcell-hil.target --show-status=no
}

if [[ ${1:-} == --inside ]]; then
    shift
    inside "$@"
fi

bin=$(realpath "${1:?usage: run-in-pid1.sh BINARY}")
[[ -x $bin ]] || { echo "not executable: $bin" >&2; exit 2; }

# Machines that cannot host a PID-1 systemd skip loudly; anything else that
# goes wrong below is a failure.
if [[ $(id -u) -ne 0 ]]; then
    echo "skipped: needs root (run with sudo)" >&2
    exit 0
fi
if ! unshare --pid --fork --mount --mount-proc --net --uts --ipc --cgroup true 2>/dev/null; then
    echo "skipped: this machine does not allow the namespaces (unshare failed)" >&2
    exit 0
fi

# A cgroup of our own on the host's cgroup2 hierarchy becomes the root of
# the namespace's; systemd builds its tree inside it.
if [[ $(stat -fc %T /sys/fs/cgroup) == cgroup2fs ]]; then
    cgroot=/sys/fs/cgroup
elif [[ $(stat -fc %T /sys/fs/cgroup/unified 2>/dev/null) == cgroup2fs ]]; then
    cgroot=/sys/fs/cgroup/unified
else
    echo "skipped: no cgroup2 hierarchy" >&2
    exit 0
fi
cgroup=$cgroot/pickcell-hil-$$
mkdir "$cgroup"
unshare_pid= ns_pid=
cleanup() {
    local status=$?
    set +e
    [[ -n $ns_pid ]] && kill -9 "$ns_pid" 2>/dev/null
    [[ -n $unshare_pid ]] && wait "$unshare_pid" 2>/dev/null
    echo $$ > "$cgroot/cgroup.procs"
    # Remove the namespace's cgroup tree, deepest first, once the kernel
    # has finished killing its processes.
    for _ in $(seq 50); do
        find "$cgroup" -depth -type d -exec rmdir {} + 2>/dev/null
        [[ -d $cgroup ]] || break
        sleep 0.1
    done
    exit "$status"
}
trap cleanup EXIT
echo $$ > "$cgroup/cgroup.procs"

passed=0 failed=0
pass() { echo "ok: $*"; passed=$((passed + 1)); }
fail() { echo "FAILED: $*"; failed=$((failed + 1)); }

container=pickcell-hil unshare --pid --fork --mount --mount-proc --net --uts --ipc --cgroup \
    "$0" --inside "$bin" &
unshare_pid=$!

for _ in $(seq 100); do
    ns_pid=$(cat /proc/$unshare_pid/task/$unshare_pid/children 2>/dev/null | awk '{print $1}')
    [[ -n $ns_pid ]] && break
    sleep 0.1
done
[[ -n $ns_pid ]] || { echo "the namespace did not start" >&2; exit 1; }
in_ns() { nsenter -t "$ns_pid" -m -p -- "$@"; }
show() { in_ns systemctl show -P "$2" "$1"; }
dump() {
    in_ns systemctl status --no-pager pickcell.service pickcell-camera.service || true
    for unit in pickcell pickcell-camera; do
        echo "--- $unit.service output"
        in_ns cat $hil/$unit.log 2>/dev/null | sed -e 's/\x1b\[[0-9;]*m//g' | tail -25
    done
}
wait_for() { # SECONDS DESCRIPTION COMMAND...
    local seconds=$1 what=$2
    shift 2
    for _ in $(seq $((seconds * 10))); do
        if "$@" >/dev/null 2>&1; then return 0; fi
        kill -0 "$ns_pid" 2>/dev/null || { echo "the namespace's systemd died" >&2; exit 1; }
        sleep 0.1
    done
    echo "timed out after $seconds s waiting for: $what" >&2
    return 1
}
is_active() { [[ $(in_ns systemctl is-active "$1") == active ]]; }
restarts_above() { (($(show pickcell.service NRestarts) > $1)); }
# The unit's main pid, 0 if none (never `kill 0`: that signals this
# script's own process group).
main_pid() { show pickcell.service MainPID; }
# READY=1 again after a restart: active, with a main pid other than before.
ready_again() { is_active pickcell.service && (($(show pickcell.service MainPID) != $1)); }

wait_for 30 "systemd up" in_ns systemctl is-system-running || true
echo "systemd in the namespace: $(in_ns systemctl is-system-running || true)"
in_ns systemctl start pickcell.service || true

# 1. Ready: Type=notify, so "active" means READY=1 arrived.
if wait_for 90 "active" is_active pickcell.service; then
    pass "pickcell.service became active (READY=1 after the arm and a frame): status \"$(show pickcell.service StatusText)\", NRestarts $(show pickcell.service NRestarts)"
else
    fail "pickcell.service did not become active: $(in_ns systemctl is-active pickcell.service)"
fi

# 2. Restarted when killed. Right after READY=1 perception is still busy
# with the first frame, so nothing is held yet (see notes/systemd.md for a
# restart while a workpiece is held).
check_kill() {
    local before main
    before=$(show pickcell.service NRestarts)
    main=$(main_pid)
    ((main > 0)) || { fail "kill -9: pickcell.service has no main process"; return; }
    in_ns kill -9 "$main"
    if wait_for 20 "restart" restarts_above "$before" && wait_for 90 "ready again" ready_again "$main"; then
        pass "kill -9 of pid $main: restarted (NRestarts $before -> $(show pickcell.service NRestarts)), ready again as pid $(main_pid)"
    else
        fail "not restarted and ready after kill -9 (NRestarts $(show pickcell.service NRestarts), $(in_ns systemctl is-active pickcell.service))"
    fi
}
check_kill

# 3. A missed watchdog is noticed. A stopped process sends no pings; systemd
# follows its WatchdogSignal= (SIGABRT) with SIGCONT, which ends it.
watchdog_result() { [[ $(show pickcell.service Result) == watchdog ]]; }
check_watchdog() {
    local before main timeout
    before=$(show pickcell.service NRestarts)
    timeout=$(show pickcell.service WatchdogUSec)
    main=$(main_pid)
    ((main > 0)) || { fail "watchdog: pickcell.service has no main process"; return; }
    in_ns kill -STOP "$main"
    if ! wait_for 30 "watchdog result" watchdog_result; then
        in_ns kill -CONT "$main" 2>/dev/null || true
        fail "missed watchdog not noticed within 30 s (WatchdogUSec $timeout, Result $(show pickcell.service Result))"
        return
    fi
    if wait_for 30 "restart" restarts_above "$before" && wait_for 90 "ready again" ready_again "$main"; then
        pass "missed watchdog noticed (WatchdogUSec $timeout, pid $main stopped, Result=watchdog); restarted (NRestarts $before -> $(show pickcell.service NRestarts)), ready again"
    else
        fail "watchdog noticed but not restarted and ready (NRestarts $(show pickcell.service NRestarts))"
    fi
}
check_watchdog

# 4. Pinged while running (a pick runs meanwhile): a watchdog timeout and a
# bit later the same process is still active and no restart happened.
check_pinged() {
    local before main timeout
    before=$(show pickcell.service NRestarts)
    main=$(main_pid)
    timeout=$(show pickcell.service WatchdogUSec)
    [[ $timeout =~ ^[0-9]+s$ ]] || { fail "unexpected WatchdogUSec $timeout"; return; }
    sleep $((${timeout%s} + 3))
    if is_active pickcell.service && (($(main_pid) == main && $(show pickcell.service NRestarts) == before)); then
        pass "pid $main pinged the watchdog: still active after $((${timeout%s} + 3)) s (WatchdogUSec $timeout), status \"$(show pickcell.service StatusText)\""
    else
        fail "not kept alive by watchdog pings (Result $(show pickcell.service Result), NRestarts $(show pickcell.service NRestarts))"
    fi
}
check_pinged

# 5. Clean stop: STOPPING=1 carries the status "safe stop"; the exit after
# a requested stop must count as a success, or every `systemctl stop` leaves
# the unit failed.
main=$(main_pid)
in_ns systemctl stop pickcell.service || true
result=$(show pickcell.service Result)
status=$(show pickcell.service ExecMainStatus)
text=$(show pickcell.service StatusText)
if [[ $result == success && $text == "safe stop" ]]; then
    pass "systemctl stop of pid $main: SIGTERM handled, STOPPING sent (status \"$text\"), exit status $status (Result=$result)"
else
    fail "systemctl stop of pid $main: status \"$text\", exit status $status, Result=$result"
fi

((failed == 0)) || dump
echo "$passed passed, $failed failed"
((failed == 0))
