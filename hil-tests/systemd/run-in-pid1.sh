#!/usr/bin/env bash
# Proves systemd/pickcell.service under a real systemd as PID 1, booted in
# fresh namespaces (pid, mount, net, uts, ipc, cgroup) so that the host is
# not touched: /etc, /var/lib, /tmp, /run, /dev/shm and /usr/local/bin are
# private copies or tmpfs inside, and only the test's own units are visible.
#
#   run-in-pid1.sh BINARY
#
# BINARY is installed as /usr/local/bin/pickcell; the shipped unit runs with
# only its command line replaced by a drop-in (PICKCELL_ARGS, default
# `service selftest`, the shipped diagnostic that notifies like `pickcell
# run`). The camera unit runs /bin/sleep (as Type=exec), to check that the two
# units share iceoryx2's /tmp and /dev/shm. Checks, in order:
#   1. the unit becomes active only through READY=1, with its status text;
#   2. both units share /tmp (JoinsNamespaceOf=) and /dev/shm;
#   3. kill -9 of the main process: the unit is restarted (NRestarts + 1);
#   4. a missed watchdog (WATCHDOG_ARGS, default `service selftest
#      --stop-pinging-after 3`): systemd notices and restarts the unit;
#   5. systemctl stop: STOPPING=1 and a clean exit (Result=success).
# Needs root, unshare, nsenter, useradd and systemd at /lib/systemd/systemd.
# Prints "N passed, M failed" and exits non-zero if any check failed.
set -euo pipefail

PICKCELL_ARGS=${PICKCELL_ARGS:-service selftest}
WATCHDOG_ARGS=${WATCHDOG_ARGS:-service selftest --stop-pinging-after 3}
here=$(cd "$(dirname "$0")" && pwd)
units_src=$(cd "$here/../../systemd" && pwd)

inside() {
    # PID 1 of the new namespaces: make the world private, then become systemd.
    local bin=$1 work=/run/pickcell-hil
    mount --make-rprivate /
    mount -t tmpfs tmpfs /run
    mkdir -p $work/etc-upper $work/etc-work $work/units $work/bin
    cp "$bin" $work/bin/pickcell
    mount -t overlay overlay -o lowerdir=/etc,upperdir=$work/etc-upper,workdir=$work/etc-work /etc
    for dir in /tmp /var/tmp /var/lib /dev/shm /usr/local/bin; do
        mount -t tmpfs tmpfs "$dir"
    done
    install -m 0755 $work/bin/pickcell /usr/local/bin/pickcell
    useradd --system --user-group --no-create-home --home-dir /var/lib/pickcell pickcell
    : > /etc/machine-id
    umount -R /sys/fs/cgroup
    mount -t cgroup2 cgroup2 /sys/fs/cgroup

    cp "$units_src/pickcell.service" "$units_src/pickcell-camera.service" $work/units/
    # Stand-ins for the targets the units depend on; no host unit is visible.
    for target in sysinit basic shutdown multi-user sockets paths timers local-fs; do
        printf '[Unit]\nDescription=test stand-in for %s.target\n' $target > $work/units/$target.target
    done
    printf '[Unit]\nDescription=pickcell HIL test\n' > $work/units/pickcell-hil.target
    for unit in pickcell pickcell-camera; do
        mkdir -p $work/units/$unit.service.d
    done
    write_dropin pickcell "$PICKCELL_ARGS"
    # The camera unit only has to run for the sharing check; its real
    # command needs cameras, so it runs sleep, which never notifies.
    write_dropin pickcell-camera "" /bin/sleep infinity
    echo Type=exec >> $work/units/pickcell-camera.service.d/hil.conf
    export SYSTEMD_UNIT_PATH=$work/units
    # Without a terminal systemd's own log goes nowhere; the checks read the
    # units' properties and the service's output file instead.
    exec /lib/systemd/systemd --system --unit=pickcell-hil.target --show-status=no
}

write_dropin() { # UNIT ARGS [COMMAND...]
    # Only the command line and the output change; every other setting is
    # the shipped unit's. stdout goes to a file as there is no journald.
    local unit=$1 args=$2
    shift 2
    local command=${*:-/usr/local/bin/pickcell $args}
    cat > /run/pickcell-hil/units/$unit.service.d/hil.conf <<EOF
[Service]
ExecStart=
ExecStart=$command
StandardOutput=append:/run/pickcell-hil/$unit.log
StandardError=inherit
EOF
}

if [[ ${1:-} == --inside ]]; then
    shift
    inside "$@"
fi

bin=$(realpath "${1:?usage: run-in-pid1.sh BINARY}")
[[ -x $bin ]] || { echo "not executable: $bin" >&2; exit 2; }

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
    echo "--- pickcell.service output"; in_ns cat /run/pickcell-hil/pickcell.log 2>/dev/null | tail -20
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

wait_for 30 "systemd up" in_ns systemctl is-system-running || true
echo "systemd in the namespace: $(in_ns systemctl is-system-running || true)"
in_ns systemctl start pickcell-camera.service pickcell.service || true

# 1. Ready.
if wait_for 30 "active" is_active pickcell.service; then
    pass "pickcell.service became active (Type=notify, READY=1): $(show pickcell.service StatusText)"
else
    fail "pickcell.service did not become active: $(in_ns systemctl is-active pickcell.service)"
fi

# 2. Shared /tmp and /dev/shm between the two units.
run_pid=$(show pickcell.service MainPID)
cam_pid=$(show pickcell-camera.service MainPID)
if ((run_pid > 0 && cam_pid > 0)); then
    in_ns nsenter -t "$cam_pid" -m -- sh -c 'mkdir -p /tmp/iceoryx2 && echo cam > /tmp/iceoryx2/probe && echo cam > /dev/shm/iox2_probe'
    if [[ $(in_ns nsenter -t "$run_pid" -m -- cat /tmp/iceoryx2/probe /dev/shm/iox2_probe 2>/dev/null) == $'cam\ncam' ]]; then
        pass "pickcell.service sees the camera unit's /tmp/iceoryx2 and /dev/shm"
    else
        fail "pickcell.service does not see the camera unit's /tmp/iceoryx2 or /dev/shm"
    fi
    if in_ns test ! -e /tmp/iceoryx2/probe; then
        pass "that /tmp is private to the two units"
    else
        fail "the units' /tmp is the namespace's /tmp"
    fi
else
    fail "no main pids (pickcell $run_pid, camera $cam_pid)"
fi

# 3. Restarted when killed.
before=$(show pickcell.service NRestarts)
main=$(show pickcell.service MainPID)
in_ns kill -9 "$main"
if wait_for 20 "restart" restarts_above "$before" && wait_for 20 "active" is_active pickcell.service; then
    pass "kill -9 of pid $main: restarted (NRestarts $before -> $(show pickcell.service NRestarts)), active again"
else
    fail "not restarted after kill -9 (NRestarts $(show pickcell.service NRestarts))"
fi

# 4. A missed watchdog is noticed.
in_ns sh -c "cat > /run/pickcell-hil/units/pickcell.service.d/hil.conf" <<EOF
[Service]
ExecStart=
ExecStart=/usr/local/bin/pickcell $WATCHDOG_ARGS
StandardOutput=append:/run/pickcell-hil/pickcell.log
StandardError=inherit
EOF
in_ns systemctl daemon-reload
in_ns systemctl restart pickcell.service
wait_for 30 "active" is_active pickcell.service || true
before=$(show pickcell.service NRestarts)
timeout=$(show pickcell.service WatchdogUSec)
watchdog_result() { [[ $(show pickcell.service Result) == watchdog ]]; }
# Between the timeout and the restart (RestartSec=) the unit's result reads
# "watchdog": systemd noticed the missed pings and killed the process.
if wait_for 40 "watchdog result" watchdog_result &&
    wait_for 20 "restart" restarts_above "$before" &&
    wait_for 20 "active" is_active pickcell.service; then
    pass "missed watchdog noticed (WatchdogUSec $timeout, Result=watchdog); restarted (NRestarts $before -> $(show pickcell.service NRestarts))"
else
    fail "missed watchdog not noticed within 40 s (WatchdogUSec $timeout, Result $(show pickcell.service Result))"
fi

# 5. Clean stop.
write_plain_dropin() {
    in_ns sh -c "cat > /run/pickcell-hil/units/pickcell.service.d/hil.conf" <<EOF
[Service]
ExecStart=
ExecStart=/usr/local/bin/pickcell $PICKCELL_ARGS
StandardOutput=append:/run/pickcell-hil/pickcell.log
StandardError=inherit
EOF
}
write_plain_dropin
in_ns systemctl daemon-reload
in_ns systemctl restart pickcell.service
wait_for 30 "active" is_active pickcell.service || true
in_ns systemctl stop pickcell.service
result=$(show pickcell.service Result)
if [[ $result == success ]] && in_ns grep -q "stop requested" /run/pickcell-hil/pickcell.log; then
    pass "systemctl stop: SIGTERM handled, STOPPING sent, clean exit (Result=$result)"
else
    fail "systemctl stop: Result=$result"
fi

((failed == 0)) || dump
echo "$passed passed, $failed failed"
((failed == 0))
