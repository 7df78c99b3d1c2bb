//! Prints the mean RGB of one frame of a video: `frame_stats VIDEO N`.
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (Some(path), Some(n)) = (args.get(1), args.get(2).and_then(|s| s.parse().ok())) else {
        eprintln!("usage: frame_stats VIDEO N");
        std::process::exit(2);
    };
    let mut source = match sagitta_engine::video::open(std::path::Path::new(path), None) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("Error: {e}");
            std::process::exit(1);
        }
    };
    match source.frame(n) {
        Ok(frame) => {
            let mut sum = [0f64; 3];
            for p in frame.rgb.pixels() {
                for (c, s) in sum.iter_mut().enumerate() {
                    *s += f64::from(p[c]);
                }
            }
            let count = f64::from(frame.rgb.width() * frame.rgb.height());
            println!(
                "frame {n} at {:.4} s: mean RGB {:.3} {:.3} {:.3}",
                frame.time_s,
                sum[0] / count,
                sum[1] / count,
                sum[2] / count
            );
        }
        Err(e) => {
            eprintln!("Error: {e}");
            std::process::exit(1);
        }
    }
}
