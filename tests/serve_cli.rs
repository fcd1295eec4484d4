//! `maskcontrol serve` as a user starts it: the address it prints answers, a host beyond the
//! loopback interface is warned about, and bad limits are refused.

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Command, Stdio};

use common::*;

#[test]
fn serve_prints_where_it_listens_and_answers_there() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_maskcontrol"))
        .args(["serve", "--host", "0.0.0.0", "--port", "0", "--workers", "1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let port =
        line.split("http://").nth(1).and_then(|a| a.split_whitespace().next()).and_then(|a| a.rsplit(':').next()).unwrap_or_default();
    let port: u16 = port.parse().unwrap_or_else(|_| panic!("no address in {line:?}"));
    let mut stream = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream.write_all(b"GET /api/info HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n").unwrap();
    let mut answer = String::new();
    stream.read_to_string(&mut answer).unwrap();
    child.kill().unwrap();
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    child.wait().unwrap();
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    assert!(answer.contains("\"right_wrist\"") && answer.contains("\"accurate\""), "{answer}");
    assert!(err.contains("warning: serving on 0.0.0.0"), "{err}");
}

#[test]
fn serve_refuses_bad_limits_cleanly() {
    assert_clean_failure(&maskcontrol(&["serve", "--queue", "0"]), "--queue");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    assert_clean_failure(&maskcontrol(&["serve", "--port", &port]), &format!("cannot listen on 127.0.0.1:{port}"));
}
