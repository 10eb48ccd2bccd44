//! Starting QEMU: the command line ([`QemuRun`]), a running QEMU whose
//! UART is on a pseudo-terminal ([`QemuProcess`]), and a run to its exit
//! ([`run_to_exit`]).

use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The QEMU machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Machine {
    /// `mps2-an386` (Cortex-M4F): the board the firmware's QEMU build runs
    /// on, with semihosting (the row file, the command line words).
    Mps2An386,
    /// `netduinoplus2` (an STM32F405): the STM32F4 board's own binary.
    Netduinoplus2,
}

/// Where one of QEMU's serial ports goes.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Serial {
    /// A pseudo-terminal (`-serial pty`); QEMU names it on its stdout.
    Pty,
    /// Nowhere (`-serial null`).
    Null,
    /// Into a file (`-serial file:PATH`).
    File(PathBuf),
}

/// One QEMU run.
#[derive(Clone, Debug)]
pub struct QemuRun {
    /// The machine.
    pub machine: Machine,
    /// The board ELF (`-kernel`).
    pub elf: PathBuf,
    /// The serial ports in QEMU's order (mps2-an386: UART0 the protocol
    /// link, UART1 the defmt log; netduinoplus2: USART1, USART2 the link).
    pub serial: Vec<Serial>,
    /// Words of the board's semihosting command line (`rows=...`, `bench`;
    /// mps2-an386 only).
    pub words: Vec<String>,
    /// Deterministic instruction counting (`-icount shift=0,align=off,sleep=off`).
    pub icount: bool,
}

/// QEMU's `-opt a=b,c=d` syntax: a comma inside a value is written twice.
fn qemu_escape(s: &str) -> String {
    s.replace(',', ",,")
}

impl QemuRun {
    /// The mps2-an386 board on `elf`: UART0 (the link) on a pty, UART1
    /// (the defmt log) into `defmt_log` or nowhere, semihosting `words`.
    pub fn mps2(elf: impl Into<PathBuf>, defmt_log: Option<PathBuf>, words: Vec<String>) -> Self {
        Self {
            machine: Machine::Mps2An386,
            elf: elf.into(),
            serial: vec![Serial::Pty, defmt_log.map_or(Serial::Null, Serial::File)],
            words,
            icount: false,
        }
    }

    /// The STM32F4 binary on netduinoplus2, USART2 (the NUCLEO-F446RE's
    /// link) on a pty.
    pub fn netduinoplus2(elf: impl Into<PathBuf>) -> Self {
        Self {
            machine: Machine::Netduinoplus2,
            elf: elf.into(),
            serial: vec![Serial::Null, Serial::Pty],
            words: Vec::new(),
            icount: false,
        }
    }

    /// The QEMU command for this run. Refused: a semihosting word with
    /// white space (the board splits its command line at spaces), a log
    /// path with white space or a comma.
    pub fn command(&self) -> Result<Command, String> {
        let mut c = Command::new("qemu-system-arm");
        match self.machine {
            Machine::Mps2An386 => c.args(["-machine", "mps2-an386", "-cpu", "cortex-m4"]),
            Machine::Netduinoplus2 => c.args(["-machine", "netduinoplus2"]),
        };
        c.args(["-display", "none", "-monitor", "none"]);
        for s in &self.serial {
            match s {
                Serial::Pty => c.args(["-serial", "pty"]),
                Serial::Null => c.args(["-serial", "null"]),
                Serial::File(p) => {
                    let arg = format!("file:{}", p.display());
                    if arg.contains(char::is_whitespace) || arg.contains(',') {
                        return Err(format!("log path {arg:?} contains white space or a comma"));
                    }
                    c.arg("-serial").arg(arg)
                }
            };
        }
        if self.machine == Machine::Mps2An386 {
            let mut semi = String::from("enable=on,target=native,arg=glance");
            for w in &self.words {
                if w.chars().any(char::is_whitespace) {
                    return Err(format!(
                        "board argument `{w}` contains white space (the board splits its command line at spaces)"
                    ));
                }
                semi.push_str(",arg=");
                semi.push_str(&qemu_escape(w));
            }
            c.args(["-semihosting-config", &semi]);
        }
        if self.icount {
            c.args(["-icount", "shift=0,align=off,sleep=off"]);
        }
        c.arg("-kernel").arg(&self.elf);
        Ok(c)
    }
}

/// True when `qemu-system-arm` runs.
pub fn qemu_available() -> bool {
    Command::new("qemu-system-arm")
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// What becomes of QEMU's stdout (the board's semihosting output) besides
/// the line naming the pty.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Echo {
    /// Printed on stdout as it comes (`cargo xtask qemu`).
    Stdout,
    /// Printed on stderr as it comes (the tests).
    Stderr,
    /// Read and dropped, so QEMU never blocks on it (the demo).
    Drop,
}

/// A running QEMU whose protocol link is on a pseudo-terminal; killed on
/// drop.
pub struct QemuProcess {
    child: Child,
    /// The pty QEMU named for the link.
    pub pty: String,
}

impl QemuProcess {
    /// Start `run` (with one [`Serial::Pty`]) and wait up to `limit` until
    /// QEMU names the pty. Its stdout is read by a thread and echoed as
    /// `echo` says.
    pub fn spawn(run: &QemuRun, echo: Echo, limit: Duration) -> Result<Self, String> {
        Self::spawn_command(run.command()?, echo, limit)
    }

    /// [`spawn`](Self::spawn) of a prepared command (e.g. with a `pre_exec`
    /// hook added).
    pub fn spawn_command(
        mut command: Command,
        echo: Echo,
        limit: Duration,
    ) -> Result<Self, String> {
        let mut child = command
            .stdout(Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot start qemu-system-arm: {e}"))?;
        let Some(stdout) = child.stdout.take() else {
            kill(&mut child);
            return Err("no QEMU stdout".into());
        };
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(stdout);
            let mut line = String::new();
            while r.read_line(&mut line).is_ok_and(|n| n > 0) {
                match line.trim().strip_prefix("char device redirected to ") {
                    Some(rest) => {
                        if let Some(p) = rest.split_whitespace().next() {
                            let _ = tx.send(p.to_string());
                        }
                    }
                    None => match echo {
                        Echo::Stdout => print!("{line}"),
                        Echo::Stderr => eprint!("{line}"),
                        Echo::Drop => {}
                    },
                }
                line.clear();
            }
        });
        let deadline = Instant::now() + limit;
        loop {
            match rx.recv_timeout(Duration::from_millis(100)) {
                Ok(pty) => return Ok(Self { child, pty }),
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    kill(&mut child);
                    return Err("QEMU ended before naming its pty".into());
                }
                Err(mpsc::RecvTimeoutError::Timeout) if Instant::now() > deadline => {
                    kill(&mut child);
                    return Err(format!("QEMU did not name its pty within {limit:?}"));
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
            }
        }
    }

    /// Whether QEMU is still running.
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// QEMU's exit status if it has ended.
    pub fn try_wait(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Stop QEMU; its exit status if it had ended by itself.
    pub fn stop(mut self) -> Option<ExitStatus> {
        let ended = self.try_wait();
        kill(&mut self.child);
        ended
    }
}

impl Drop for QemuProcess {
    fn drop(&mut self) {
        kill(&mut self.child);
    }
}

fn kill(child: &mut Child) {
    let _ = child.kill();
    let _ = child.wait();
}

/// Run `run` to its exit within `limit`; its exit status and stdout.
pub fn run_to_exit(run: &QemuRun, limit: Duration) -> Result<(ExitStatus, String), String> {
    let mut child = run
        .command()?
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start qemu-system-arm: {e}"))?;
    // Read stdout while QEMU runs, so a long output never blocks it.
    let reader = child.stdout.take().map(|mut s| {
        std::thread::spawn(move || {
            let mut out = String::new();
            let _ = s.read_to_string(&mut out);
            out
        })
    });
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().map_err(|e| e.to_string())? {
            let out = reader.and_then(|r| r.join().ok()).unwrap_or_default();
            return Ok((status, out));
        }
        if start.elapsed() > limit {
            kill(&mut child);
            return Err(format!("QEMU did not exit within {limit:?}"));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_escapes_commas_and_refuses_spaces() {
        let mut q = QemuRun::mps2("x.elf", None, vec!["rows=/a,b".into()]);
        q.icount = true;
        let c = q.command().unwrap();
        let args: Vec<String> = c.get_args().map(|a| a.to_string_lossy().into()).collect();
        assert!(args.contains(&"enable=on,target=native,arg=glance,arg=rows=/a,,b".to_string()));
        assert!(args.contains(&"shift=0,align=off,sleep=off".to_string()));
        assert_eq!(
            args.iter().filter(|a| *a == "-serial").count(),
            2,
            "{args:?}"
        );
        q.words = vec!["rows=/a b".into()];
        assert!(q.command().is_err());
        let n = QemuRun::netduinoplus2("y.elf").command().unwrap();
        let args: Vec<String> = n.get_args().map(|a| a.to_string_lossy().into()).collect();
        assert!(args.contains(&"netduinoplus2".to_string()));
        assert!(!args.iter().any(|a| a.starts_with("enable=on")));
    }
}
