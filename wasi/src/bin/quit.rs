//! Misbehaves for the sandbox's tests: exits with status 3 and prints
//! nothing. Where the problems are hidden the server does not say which
//! status (a module could choose it to tell something of the problem).

fn main() {
    eprintln!("quit: exiting with status 3");
    std::process::exit(3);
}
