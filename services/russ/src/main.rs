fn main() {
    println!("russ: under construction");
}
