/* A minimal JSON reader for the host tests (objects, arrays, strings without escapes beyond \" and
 * \\, numbers, true/false/null): enough for firmware/vectors.json. Not used on the rig. */
#ifndef JSON_MIN_H
#define JSON_MIN_H

typedef enum { J_NULL, J_BOOL, J_NUM, J_STR, J_ARR, J_OBJ } jtype;

typedef struct jnode {
    jtype type;
    double num;
    char *str;           /* J_STR: NUL-terminated */
    char *key;           /* member name inside an object */
    struct jnode *child; /* first element or member */
    struct jnode *next;
} jnode;

jnode *json_parse_file(const char *path); /* NULL on a read or syntax error (a message on stderr) */
const jnode *json_get(const jnode *obj, const char *key);
int json_len(const jnode *arr);
const jnode *json_at(const jnode *arr, int i);

#endif
