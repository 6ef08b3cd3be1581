//! What a program prints as its result. `println!` panics when the reader of standard
//! output has gone (`vibrosim sweep … | head -1`, `ground-station report M | true`):
//! a backtrace and exit 101 for a pipeline that did what its user asked. [`outln!`]
//! prints the same line, and a reader gone ends the output without a word: the program
//! goes on (a demo keeps running) or ends as it would have. Any other failure to write
//! (a full disk behind `> out.csv`) is an error: said once, exit 1.

use std::io::{ErrorKind, Write};

/// Writes `line` and a newline to standard output (see the module's doc).
pub fn line(line: std::fmt::Arguments<'_>) {
    let mut out = std::io::stdout().lock();
    let written = out
        .write_fmt(line)
        .and_then(|()| out.write_all(b"\n"))
        .and_then(|()| out.flush());
    match written {
        Ok(()) => {}
        Err(e) if e.kind() == ErrorKind::BrokenPipe => {}
        Err(e) => {
            let program = std::env::args().next().unwrap_or_default();
            let program = std::path::Path::new(&program)
                .file_name()
                .map(|name| name.to_string_lossy().into_owned())
                .unwrap_or_default();
            eprintln!("{program}: error: cannot write the output: {e}");
            std::process::exit(1);
        }
    }
}

/// `println!` for a program's output, quiet when its reader has gone ([`line`]).
#[macro_export]
macro_rules! outln {
    () => {
        $crate::stdout::line(format_args!(""))
    };
    ($($arg:tt)*) => {
        $crate::stdout::line(format_args!($($arg)*))
    };
}
