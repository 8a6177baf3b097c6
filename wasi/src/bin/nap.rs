//! Misbehaves for the sandbox's tests: sleeps for an hour. Sleeping waits in
//! the host (WASI's poll_oneoff), where the time limit cannot reach, so the
//! sandbox refuses it: the sleep fails and the module stops at once.

fn main() {
    eprintln!("nap: sleeping for an hour");
    std::thread::sleep(std::time::Duration::from_secs(3600));
    eprintln!("nap: awake");
}
