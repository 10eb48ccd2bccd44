//! `glance`: the command-line front end. See `glance --help`.

fn main() {
    eprintln!("glance: no subcommands yet");
    std::process::exit(2);
}
