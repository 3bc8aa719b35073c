//! A client of the twin's pty killed with SIGKILL, as systemd's restart or a
//! crash leaves it: it had the port in exclusive mode (TIOCEXCL, as
//! serialport opens it) and never cleared it. The next client must find the
//! port as a real serial port's last close leaves it: free.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command as Process, Stdio};
use std::time::{Duration, Instant};

use firmware_protocol::{Command, Reply};
use hil_tests::{Port, Twin};

/// Set in the re-executed test binary: hold the port at this path.
const CLIENT_ENV: &str = "PICKCELL_HIL_EXCLUSIVE_CLIENT";
const TEST_NAME: &str = "a_client_killed_with_sigkill_leaves_the_port_free";
/// What the client prints once it holds the port and has talked to the arm.
const READY: &str = "client ready";

/// The client process: opens the port exclusively, proves the link with a
/// GetPose, says so, and waits to be killed (or gives up after a minute if
/// the test that started it has gone).
fn serve_as_client(link: &Path) -> ! {
    let mut port = Port::open(link);
    port.set_exclusive();
    assert!(matches!(port.get(Command::GetPose), Reply::Pose(_)));
    println!("{READY}");
    std::thread::sleep(Duration::from_secs(60));
    std::process::exit(1);
}

/// Opens the port as a restarted driver would, retrying for a moment: the
/// twin clears a dead client's exclusivity on the kernel's close event, a
/// few milliseconds after the kill.
fn reopen(link: &Path) -> Result<Port, String> {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let why = match Port::try_open(link) {
            // Root's opens pass even an exclusive port; the flag tells.
            Ok(port) if !port.is_exclusive() => return Ok(port),
            Ok(_) => "opened (as root), but still in exclusive mode".to_owned(),
            Err(e) => e.to_string(),
        };
        if Instant::now() >= deadline {
            return Err(why);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_client_killed_with_sigkill_leaves_the_port_free() {
    if let Some(link) = std::env::var_os(CLIENT_ENV) {
        serve_as_client(Path::new(&link));
    }
    let twin = Twin::start(&[]);
    let mut client = Process::new(std::env::current_exe().expect("test executable"))
        .args(["--exact", TEST_NAME, "--nocapture", "--test-threads=1"])
        .env(CLIENT_ENV, &twin.link)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn the client process");
    let ready = BufReader::new(client.stdout.take().expect("client stdout"))
        .lines()
        .map_while(Result::ok)
        .any(|line| line.contains(READY));
    assert!(ready, "the client process did not get the port");

    // While the client lives the port is its own: others get EBUSY, or, as
    // root, a port in exclusive mode. Opening and closing it meanwhile must
    // not free it.
    match Port::try_open(&twin.link) {
        Ok(other) => assert!(other.is_exclusive(), "the live client's port is exclusive"),
        Err(e) => assert_eq!(
            e.raw_os_error(),
            Some(rustix::io::Errno::BUSY.raw_os_error())
        ),
    }
    std::thread::sleep(Duration::from_millis(50));
    match Port::try_open(&twin.link) {
        Ok(other) => assert!(other.is_exclusive(), "still exclusive after another close"),
        Err(e) => assert_eq!(
            e.raw_os_error(),
            Some(rustix::io::Errno::BUSY.raw_os_error())
        ),
    }

    client.kill().expect("SIGKILL the client");
    let status = client.wait().expect("wait for the client");
    assert!(!status.success(), "the client was killed: {status}");

    let mut port = reopen(&twin.link).unwrap_or_else(|why| {
        panic!(
            "a new client cannot have {} after the old one was killed: {why}",
            twin.link.display()
        )
    });
    port.set_exclusive();
    assert!(matches!(port.get(Command::GetPose), Reply::Pose(_)));
    port.get(Command::QueueStart);
    let index = port.queue(Command::Wait { ms: 1 });
    assert!(port.wait_for(index, Duration::from_secs(2)));
    drop(port);
    twin.stop();
}
