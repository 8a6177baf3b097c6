//! Misbehaves for the sandbox's tests: allocates far more memory than the
//! sandbox allows, 64 MiB at a time, and touches it.

fn main() {
    let mut blocks: Vec<Vec<u8>> = Vec::new();
    loop {
        blocks.push(vec![1u8; 64 << 20]);
        eprintln!("hog: {} MiB held", blocks.len() * 64);
    }
}
