//! Float64 reference of [`matmul`](super::matmul): batched products with transposes.

use super::matmul::dims;

/// `op(a) op(b)` for (B, r, c) operands of shapes `ash`, `bsh`: (B, m, n).
pub fn bmm(a: &[f64], ash: &[usize], b: &[f64], bsh: &[usize], ta: bool, tb: bool) -> Vec<f64> {
    let (batch, m, k, n) = dims(ash, bsh, ta, tb).expect("shapes fit");
    let mut c = vec![0.0; batch * m * n];
    for bi in 0..batch {
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0;
                for q in 0..k {
                    let x = if ta {
                        a[(bi * k + q) * m + i]
                    } else {
                        a[(bi * m + i) * k + q]
                    };
                    let y = if tb {
                        b[(bi * n + j) * k + q]
                    } else {
                        b[(bi * k + q) * n + j]
                    };
                    s += x * y;
                }
                c[(bi * m + i) * n + j] = s;
            }
        }
    }
    c
}
