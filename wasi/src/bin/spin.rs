//! Misbehaves for the sandbox's tests: never ends. The server stops it at
//! its time limit.

fn main() {
    eprintln!("spin: looping forever");
    let mut n: u64 = 0;
    loop {
        n = std::hint::black_box(n.wrapping_add(1));
    }
}
