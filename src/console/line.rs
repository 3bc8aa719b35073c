//! Line editing for the console TTY, without I/O: the TTY is in raw mode,
//! so the console echoes what a terminal user expects itself. Printable
//! ASCII is echoed, a PIN after `login ` as `*`; Backspace/DEL erases,
//! Ctrl-U erases the line, Ctrl-C abandons it; CR, LF or CR LF end it;
//! escape sequences (arrow keys) and other control bytes are dropped.

/// The longest line the console takes; longer input rings the bell.
pub const MAX_LINE: usize = 200;

const BACKSPACE: u8 = 0x08;
const DEL: u8 = 0x7F;
const CTRL_C: u8 = 0x03;
const CTRL_U: u8 = 0x15;
const ESC: u8 = 0x1B;
const BELL: u8 = 0x07;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Escape {
    None,
    /// After ESC.
    Start,
    /// After ESC [: parameters until a final byte (0x40..=0x7E).
    Csi,
}

/// What one input byte did.
#[derive(Debug, PartialEq, Eq)]
pub enum Fed {
    /// Bytes to echo (possibly none).
    Echo(&'static [u8]),
    /// Echo this one printable byte, or `*` for a PIN digit.
    EchoByte(u8),
    /// A whole line (without its end); the end's CR LF is to be echoed.
    Line(String),
    /// The line was abandoned (Ctrl-C): echo `^C` and a new line.
    Abandoned,
}

#[derive(Debug)]
pub struct LineEditor {
    line: Vec<u8>,
    escape: Escape,
    /// The last line ended with CR: a LF right after it is part of that end.
    after_cr: bool,
}

impl Default for LineEditor {
    fn default() -> Self {
        LineEditor {
            line: Vec::with_capacity(MAX_LINE),
            escape: Escape::None,
            after_cr: false,
        }
    }
}

impl LineEditor {
    /// Whether the characters typed now are a PIN: the line so far is
    /// `login` and a blank, in any case, after optional blanks.
    fn in_pin(&self) -> bool {
        let text = self.line.trim_ascii_start();
        text.len() > 5 && text[..5].eq_ignore_ascii_case(b"login") && text[5].is_ascii_whitespace()
    }

    pub fn feed(&mut self, byte: u8) -> Fed {
        let after_cr = std::mem::take(&mut self.after_cr);
        match self.escape {
            Escape::Start => {
                self.escape = if byte == b'[' {
                    Escape::Csi
                } else {
                    Escape::None
                };
                return Fed::Echo(b"");
            }
            Escape::Csi => {
                if (0x40..=0x7E).contains(&byte) {
                    self.escape = Escape::None;
                }
                return Fed::Echo(b"");
            }
            Escape::None => {}
        }
        match byte {
            b'\n' if after_cr => Fed::Echo(b""),
            b'\r' | b'\n' => {
                self.after_cr = byte == b'\r';
                let line = String::from_utf8_lossy(&self.line).into_owned();
                self.line.clear();
                Fed::Line(line)
            }
            BACKSPACE | DEL => match self.line.pop() {
                Some(_) => Fed::Echo(b"\x08 \x08"),
                None => Fed::Echo(b""),
            },
            CTRL_U => {
                let n = self.line.len();
                self.line.clear();
                Fed::Echo(erase(n))
            }
            CTRL_C => {
                self.line.clear();
                Fed::Abandoned
            }
            ESC => {
                self.escape = Escape::Start;
                Fed::Echo(b"")
            }
            0x20..=0x7E if self.line.len() < MAX_LINE => {
                let pin = self.in_pin() && byte != b' ';
                self.line.push(byte);
                Fed::EchoByte(if pin { b'*' } else { byte })
            }
            0x20..=0x7E => Fed::Echo(&[BELL]),
            _ => Fed::Echo(b""),
        }
    }
}

/// Backspace, blank, backspace `n` times, from a table (no allocation).
fn erase(n: usize) -> &'static [u8] {
    const UNIT: [u8; 3] = [BACKSPACE, b' ', BACKSPACE];
    static TABLE: [u8; 3 * MAX_LINE] = {
        let mut t = [0u8; 3 * MAX_LINE];
        let mut i = 0;
        while i < 3 * MAX_LINE {
            t[i] = UNIT[i % 3];
            i += 1;
        }
        t
    };
    &TABLE[..3 * n.min(MAX_LINE)]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds `input`; returns the echo (lines end in CR LF) and the lines.
    fn type_in(editor: &mut LineEditor, input: &[u8]) -> (Vec<u8>, Vec<String>) {
        let mut echo = Vec::new();
        let mut lines = Vec::new();
        for &b in input {
            match editor.feed(b) {
                Fed::Echo(bytes) => echo.extend_from_slice(bytes),
                Fed::EchoByte(b) => echo.push(b),
                Fed::Line(line) => {
                    echo.extend_from_slice(b"\r\n");
                    lines.push(line);
                }
                Fed::Abandoned => echo.extend_from_slice(b"^C\r\n"),
            }
        }
        (echo, lines)
    }

    #[test]
    fn a_line_is_echoed_and_ends_with_cr_lf_or_either() {
        let mut e = LineEditor::default();
        let (echo, lines) = type_in(&mut e, b"status\r\npause\rresume\n");
        assert_eq!(lines, ["status", "pause", "resume"]);
        assert_eq!(echo, b"status\r\npause\r\nresume\r\n");
        // An empty line after CR LF is still a line.
        let (_, lines) = type_in(&mut e, b"\r\n\r\n");
        assert_eq!(lines, ["", ""]);
    }

    #[test]
    fn backspace_and_ctrl_u_erase_ctrl_c_abandons() {
        let mut e = LineEditor::default();
        let (echo, lines) = type_in(&mut e, b"hmx\x7f\x08ome\r");
        assert_eq!(lines, ["home"]);
        assert_eq!(echo, b"hmx\x08 \x08\x08 \x08ome\r\n");
        let (echo, lines) = type_in(&mut e, b"st\x15ack\r");
        assert_eq!(lines, ["ack"]);
        assert_eq!(echo, b"st\x08 \x08\x08 \x08ack\r\n");
        let (echo, lines) = type_in(&mut e, b"stop\x03\r");
        assert_eq!(lines, [""]);
        assert_eq!(echo, b"stop^C\r\n\r\n");
    }

    #[test]
    fn a_pin_is_echoed_as_stars() {
        let mut e = LineEditor::default();
        let (echo, lines) = type_in(&mut e, b"  LOGIN 2468\r");
        assert_eq!(lines, ["  LOGIN 2468"]);
        assert_eq!(echo, b"  LOGIN ****\r\n");
    }

    #[test]
    fn escape_sequences_and_control_bytes_are_dropped() {
        let mut e = LineEditor::default();
        let (echo, lines) = type_in(&mut e, b"st\x1b[Aat\x1b[1;5Cus\x00\x01\r");
        assert_eq!(lines, ["status"]);
        assert_eq!(echo, b"status\r\n");
    }

    #[test]
    fn an_overlong_line_rings_the_bell() {
        let mut e = LineEditor::default();
        let input = vec![b'x'; MAX_LINE + 2];
        let (echo, _) = type_in(&mut e, &input);
        assert_eq!(echo.len(), MAX_LINE + 2);
        assert_eq!(&echo[MAX_LINE..], &[BELL, BELL]);
        let (_, lines) = type_in(&mut e, b"\r");
        assert_eq!(lines[0].len(), MAX_LINE);
    }
}
