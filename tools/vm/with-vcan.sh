#!/usr/bin/env bash
# with-vcan.sh CMD [ARGS...] — run CMD where a SocketCAN vcan0 interface is up; exit with CMD's status.
#
# With AF_CAN in the host kernel (and vcan0 present or creatable) CMD runs directly. Otherwise one
# virtme-ng VM boots the newest Debian kernel in /boot over the host filesystem, brings up vcan0 and runs
# CMD there (KVM first with a short boot timeout, then TCG). See docs/protocols.md,
# "SocketCAN".
#
# CMD's stdout and stderr are streamed (merged) to stdout; with-vcan's own lines go to stderr.
# Exit status: CMD's; 125 when vcan0 could not be provided (never a silent success, CI or not);
# 124 when the VM exceeded its time budget; 5 when CMD is pytest and no test actually ran.
#
# Tunables (environment): WITH_VCAN_FORCE_VM=1 (use the VM even if the host has AF_CAN),
# WITH_VCAN_NO_KVM=1, WITH_VCAN_BOOT_DIR (/boot), WITH_VCAN_KVM_BOOT_TIMEOUT (s, 20), WITH_VCAN_TCG_BOOT_TIMEOUT (s, 180),
# WITH_VCAN_TIMEOUT (s, whole VM part incl. boots, 600), WITH_VCAN_CPUS (2), WITH_VCAN_MEMORY (2G).
set -euo pipefail

readonly PROG=with-vcan
REPO_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
readonly REPO_ROOT

say() { printf '%s: %s\n' "$PROG" "$*" >&2; }

# microseconds since the epoch; the locale may use ',' as the decimal separator
now_us() {
	local t=${EPOCHREALTIME//[.,]/}
	echo "$((10#$t))"
}
fmt_s() { printf '%d.%d' "$(($1 / 1000000))" "$((($1 % 1000000) / 100000))"; }

T0=$(now_us)
MODE=none
BOOT_US=0
VM_PID=
TEE_PID=
TMP=

kill_vm() {
	[[ -n $VM_PID ]] || return 0
	# vng -> virtme-run -> qemu share the session setsid gave them: signal the whole group
	kill -TERM -- "-$VM_PID" 2>/dev/null || true
	local i
	for i in $(seq 50); do
		kill -0 "$VM_PID" 2>/dev/null || break
		sleep 0.1
	done
	kill -KILL -- "-$VM_PID" 2>/dev/null || true
	wait "$VM_PID" 2>/dev/null || true
	VM_PID=
}

cleanup() {
	kill_vm
	if [[ -n $TEE_PID ]]; then wait "$TEE_PID" 2>/dev/null || true; fi
	if [[ -n $TMP ]]; then rm -rf -- "$TMP"; fi
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# Could not provide vcan0: always non-zero, so neither CI nor `make test` can pass without SocketCAN.
fail() {
	say "ERROR: $*"
	[[ ${CI:-} == true ]] && say "CI=true: refusing to continue without vcan0"
	say "ran in $MODE, boot $(fmt_s "$BOOT_US") s, total $(fmt_s $(($(now_us) - T0))) s, exit 125 (no vcan0)"
	exit 125
}

if [[ $# -eq 0 ]]; then
	echo "usage: $0 CMD [ARGS...]" >&2
	exit 2
fi

TMP=$(mktemp -d "${TMPDIR:-/tmp}/with-vcan.XXXXXX")
LOG=$TMP/output.log
: >"$LOG"

host_has_af_can() {
	command -v python3 >/dev/null 2>&1 || return 1
	python3 - <<-'EOF' 2>/dev/null
		import socket
		socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
	EOF
}

# vcan0 is left up afterwards: other runs may be using it, and the next run reuses it
host_vcan_up() {
	if ip link show dev vcan0 >/dev/null 2>&1; then
		ip link show dev vcan0 | grep -q '[<,]UP[,>]' || ip link set up vcan0
	else
		{ modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0; } 2>/dev/null
	fi
}

is_pytest_cmd() {
	local prev= a
	for a in "$@"; do
		case ${a##*/} in pytest | py.test | pytest-3 | pytest3) return 0 ;; esac
		[[ $prev == -m && $a == pytest ]] && return 0
		prev=$a
	done
	return 1
}

# Tests that ran = passed + failed + xfailed + xpassed, from pytest's last summary line in the log.
count_tests() {
	local summary n total=0
	summary=$(sed 's/\x1b\[[0-9;]*m//g' "$LOG" |
		grep -E '(^|[ =])(no tests ran|[0-9]+ (passed|failed|errors?|skipped|xfailed|xpassed|deselected|warnings?))\b.* in [0-9.]+s' |
		tail -n 1 || true)
	for n in $(grep -oE '[0-9]+ (passed|failed|xfailed|xpassed)' <<<"$summary" | cut -d' ' -f1); do
		total=$((total + n))
	done
	echo "$total"
}

finish() {
	local rc=$1 where n
	shift
	[[ $MODE == host ]] && where="on the host" || where="in the VM"
	if is_pytest_cmd "$@"; then
		n=$(count_tests)
		say "$n tests ran $where"
		if [[ $n -eq 0 && $rc -eq 0 ]]; then
			say "ERROR: pytest reported success but no test ran (all skipped/deselected, or no summary line)"
			rc=5
		fi
	fi
	say "ran in $MODE, boot $(fmt_s "$BOOT_US") s, total $(fmt_s $(($(now_us) - T0))) s, exit $rc"
	exit "$rc"
}

# ---------------------------------------------------------------- host path
if [[ ${WITH_VCAN_FORCE_VM:-0} != 1 ]] && host_has_af_can; then
	if host_vcan_up; then
		MODE=host
		set +e
		"$@" 2>&1 | tee -a "$LOG"
		rc=${PIPESTATUS[0]}
		set -e
		finish "$rc" "$@"
	fi
	say "host has AF_CAN but vcan0 cannot be created here (not root? no vcan module?); using a VM"
else
	say "host kernel $(uname -r) has no AF_CAN; running CMD in a VM"
fi

# ---------------------------------------------------------------- VM path: preflight
VNG=$(command -v vng || true)
[[ -n $VNG ]] || VNG=$REPO_ROOT/.venv/bin/vng
[[ -x $VNG ]] || fail "virtme-ng (vng) not found in PATH or $REPO_ROOT/.venv/bin: pip install virtme-ng (make bootstrap)"
command -v qemu-system-x86_64 >/dev/null 2>&1 || fail "qemu-system-x86_64 not found: install the Debian package qemu-system-x86"

BOOT_DIR=${WITH_VCAN_BOOT_DIR:-/boot}
KERNEL=$(find "$BOOT_DIR" -maxdepth 1 -name 'vmlinuz-*' -type f 2>/dev/null | sort -V | tail -n 1)
[[ -n $KERNEL ]] || fail "no kernel image $BOOT_DIR/vmlinuz-*: install the Debian package linux-image-amd64"
[[ -r $KERNEL ]] || fail "$KERNEL is not readable (Debian installs it mode 0600: run as root or chmod a+r it)"
KVER=${KERNEL##*/vmlinuz-}
[[ -d /lib/modules/$KVER ]] || fail "no /lib/modules/$KVER for $KERNEL: reinstall the Debian package linux-image-$KVER"
modinfo -k "$KVER" vcan >/dev/null 2>&1 || fail "kernel $KVER has no vcan module (/lib/modules/$KVER)"

# The Debian kernel needs an initramfs (9p/virtio are modules), which virtme builds around a static busybox;
# it picks the first of these names, as virtme's find_binary does.
busybox=
for name in busybox-static busybox.static busybox; do
	busybox=$(command -v "$name" || true)
	[[ -n $busybox ]] && break
done
[[ -n $busybox ]] || fail "no busybox found: install the Debian package busybox-static"
if command -v file >/dev/null 2>&1 && ! file -L "$busybox" | grep -qE 'statically linked|static-pie linked'; then
	fail "$busybox is dynamically linked; virtme-ng needs a static one: install the Debian package busybox-static"
fi

# ---------------------------------------------------------------- VM path: guest side
# The guest root is the host's / over 9p, read-only (with tmpfs overlays on /tmp, /var, ...): $TMP and the
# cwd are exported read-write so markers, the exit status and CMD's own outputs reach the host.
# vng passes no environment, so the caller's is replayed from a file.
ENV_FILE=$TMP/env.sh
for name in $(compgen -e); do
	case $name in PWD | OLDPWD | SHLVL | _ | HOSTNAME | BASHOPTS | SHELLOPTS | BASH_* | COPROC*) continue ;; esac
	printf 'export %s=%q\n' "$name" "${!name}"
done >"$ENV_FILE"

printf -v cmdline '%q ' "$@"
printf -v q_tmp '%q' "$TMP"
printf -v q_cwd '%q' "$PWD"
cat >"$TMP/guest.sh" <<EOF
#!/bin/bash
: >$q_tmp/booted
. $q_tmp/env.sh
export RAESS_IN_VM=1  # suites widen reading allowances where emulated Python is ~40x slower
if ! { modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0; }; then
	echo "$PROG (vm): could not bring up vcan0 (modprobe vcan / ip link failed)" >&2
	: >$q_tmp/setup-failed
	exit 125
fi
cd $q_cwd || { echo "$PROG (vm): cannot cd to the caller's cwd" >&2; : >$q_tmp/setup-failed; exit 125; }
$cmdline </dev/null
rc=\$?
echo "\$rc" >$q_tmp/status
exit "\$rc"
EOF

VNG_ARGS=(--run "$KERNEL" --force-9p --cpus "${WITH_VCAN_CPUS:-2}" --memory "${WITH_VCAN_MEMORY:-2G}" --user root
	--rwdir "$TMP" --exec "bash $q_tmp/guest.sh")
# vng splits --rwdir on '=' (guest=host); a cwd of / or with '=' in it stays read-only
if [[ $PWD != / && $PWD != *=* && $PWD != "$TMP" ]]; then VNG_ARGS+=(--rwdir "$PWD"); fi

VM_DEADLINE=$(($(now_us) + ${WITH_VCAN_TIMEOUT:-600} * 1000000))

# One boot attempt. Returns 0 when CMD ran to completion (status file written), 1 when the guest never
# reached our script (boot failed or timed out), 2 when it booted but failed or ran out of time.
vm_attempt() {
	local accel=$1 boot_timeout_us=$(($2 * 1000000)) t_start now extra=()
	[[ $accel == tcg ]] && extra=(--disable-kvm)
	rm -f "$TMP/booted" "$TMP/status" "$TMP/setup-failed" "$TMP/out.fifo"
	mkfifo "$TMP/out.fifo"
	# a pipe, not a file: qemu reopens /proc/self/fd/1 for each serial port, and on a regular file those
	# independent offsets overwrite each other's output
	tee -a "$LOG" <"$TMP/out.fifo" &
	TEE_PID=$!
	t_start=$(now_us)
	# own session, so a hung boot can be killed as a group; virtme-run must be on PATH for vng
	setsid env PATH="$(dirname "$VNG"):$PATH" "$VNG" "${VNG_ARGS[@]}" "${extra[@]}" \
		>"$TMP/out.fifo" 2>&1 </dev/null &
	VM_PID=$!
	TIMED_OUT=0
	while kill -0 "$VM_PID" 2>/dev/null; do
		now=$(now_us)
		if [[ $BOOT_US -eq 0 && -e $TMP/booted ]]; then BOOT_US=$((now - t_start)); fi
		if [[ $BOOT_US -eq 0 ]] && ((now - t_start > boot_timeout_us)); then
			say "vm-$accel: no sign of the guest after $2 s; killing it"
			kill_vm
			break
		fi
		if ((now > VM_DEADLINE)); then
			say "vm-$accel: VM part exceeded ${WITH_VCAN_TIMEOUT:-600} s; killing it"
			TIMED_OUT=1
			kill_vm
			break
		fi
		sleep 0.2
	done
	VNG_RC=0
	if [[ -n $VM_PID ]]; then wait "$VM_PID" || VNG_RC=$?; fi
	VM_PID=
	wait "$TEE_PID" || true
	TEE_PID=
	if [[ $BOOT_US -eq 0 && -e $TMP/booted ]]; then BOOT_US=$(($(now_us) - t_start)); fi
	[[ -e $TMP/booted ]] || return 1
	[[ -e $TMP/status ]] || return 2
	return 0
}

attempt_rc=1
if [[ ${WITH_VCAN_NO_KVM:-0} != 1 && -r /dev/kvm && -w /dev/kvm ]]; then
	MODE=vm-kvm
	vm_attempt kvm "${WITH_VCAN_KVM_BOOT_TIMEOUT:-20}" || attempt_rc=$?
	[[ $attempt_rc -eq 1 ]] && say "vm-kvm: boot failed; falling back to TCG (no KVM)"
fi
if [[ $attempt_rc -eq 1 ]]; then
	MODE=vm-tcg
	if (($(now_us) >= VM_DEADLINE)); then fail "no time left for a TCG boot"; fi
	attempt_rc=0
	vm_attempt tcg "${WITH_VCAN_TCG_BOOT_TIMEOUT:-180}" || attempt_rc=$?
fi

case $attempt_rc in
1) fail "the VM did not boot (vng exit $VNG_RC; rerun vng with -v to see the console)" ;;
2)
	[[ -e $TMP/setup-failed ]] && fail "vcan0 could not be set up inside the VM (see messages above)"
	if [[ $TIMED_OUT -eq 1 ]]; then
		say "ERROR: CMD did not finish within the VM budget"
		say "ran in $MODE, boot $(fmt_s "$BOOT_US") s, total $(fmt_s $(($(now_us) - T0))) s, exit 124"
		exit 124
	fi
	fail "the VM stopped before CMD finished (vng exit $VNG_RC; guest crash or panic?)"
	;;
esac

rc=$(<"$TMP/status")
[[ $rc =~ ^[0-9]+$ ]] || fail "unreadable exit status '$rc' from the VM"
# vng's own exit code normally carries CMD's; the status file is the authority
[[ $VNG_RC -eq $rc ]] || say "note: vng exited $VNG_RC, CMD exited $rc; using CMD's"
finish "$rc" "$@"
